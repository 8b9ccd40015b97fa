"""The simulator's interface where an outside client finds its edges (docs/simulator.md, "Limits and rules").

The largest worlds, a rejection from every layer counted, strings refused rather than cut,
a rejected command answered where the client can hear it, worlds that end when nobody
steps them, and a client in C built from lcm-gen's C bindings.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import time

import lcm
import pytest

from fgrl import paths
from fgrl.sim.client import ResetRejected, SimClient
from fgrl.sim.world import Arena, Circle, ClosedLoop, ConvexPolygon, RobotStart, WorldSpec, reset_message
from fgrl.transport import channels, msgs


def crowded_world(n: int, kind: str, robot: str = "r0") -> WorldSpec:
    """n obstacles a few centimetres across on a grid, none within 0.6 m of the start or the goal."""
    start, goal = (5.0, 5.0), (9.0, 9.0)
    obstacles = []
    step = 0.09
    k = 0
    while len(obstacles) < n:
        x, y = 0.1 + step * (k % 108), 0.1 + step * (k // 108)
        k += 1
        if min((x - start[0]) ** 2 + (y - start[1]) ** 2, (x - goal[0]) ** 2 + (y - goal[1]) ** 2) < 0.36:
            continue
        if kind == "circle":
            obstacles.append(Circle((x, y), 0.02))
        else:
            obstacles.append(ConvexPolygon([(x - 0.02, y - 0.02), (x + 0.02, y - 0.02), (x + 0.02, y + 0.02),
                                            (x - 0.02, y + 0.02)]))  # fmt: skip
    return WorldSpec(robots=[RobotStart(robot, *start, 0.0, goal=goal)], obstacles=obstacles)


@pytest.mark.parametrize("kind", ["circle", "box"])
def test_a_world_of_10000_obstacles_is_answered_within_3_s(sim, lcm_bus, kind):
    spec = crowded_world(10_000, kind)
    message = reset_message(spec, episode_id=11, seed=0)
    assert len(message.encode()) > 250_000  # more than the kernel's default socket buffer holds
    # One try, 3 s: the answer must come to the first send (no retransmission hides a loss).
    with SimClient("r0", lcm_url=lcm_bus, timeout_s=3.0, retries=1) as c:
        c.wait_status(msgs.sim_status_t.HEARTBEAT, 3.0)
        assert c.max_reset_bytes is not None and c.max_reset_bytes >= len(message.encode())
        obs = c.reset(message)
        assert obs.ranges.min() < 3.5  # the obstacles are there
        assert c.step(0.1, 0.0).seq == obs.seq + 1


def test_a_reset_larger_than_the_simulator_carries_is_refused_with_its_size_and_the_limit(sim, lcm_bus):
    with SimClient("r0", lcm_url=lcm_bus) as c:
        c.wait_status(msgs.sim_status_t.HEARTBEAT, 3.0)
        c.max_reset_bytes = 100_000  # as a simulator on a host with a small net.core.rmem_max says
        with pytest.raises(ResetRejected, match=r"the reset is \d+ bytes, more than the 100000 bytes"):
            c.reset(reset_message(crowded_world(10_000, "circle"), episode_id=12, seed=0))


def raw_reset_with_name(name: bytes) -> bytes:
    """An encoded reset whose one robot's name is the given bytes, length field included as sent."""
    spec = WorldSpec(robots=[RobotStart("XXXXXXX", 5.0, 5.0, 0.0, goal=(9.0, 9.0))], obstacles=[])
    data = reset_message(spec, episode_id=21, seed=0).encode()
    at = data.index(b"XXXXXXX\0")
    return data[: at - 4] + len(name).to_bytes(4, "big") + name + data[at + 8 :]


def status_of_kind(client: SimClient, kind: int, timeout_s: float = 3.0):
    s = client.wait_status(kind, timeout_s)
    assert s is not None, f"no status of kind {kind}"
    return s


def test_strings_without_their_nul_are_refused_not_cut(sim, lcm_bus):
    raw = lcm.LCM(lcm_bus)
    with SimClient("badbot", lcm_url=lcm_bus) as c:
        # "badbotX" with length 7: lcm-gen's decoder would read "badbot" and build that robot's world.
        raw.publish(channels.reset("fgrl"), raw_reset_with_name(b"badbotX"))
        s = status_of_kind(c, msgs.sim_status_t.RESET_REJECTED)
        assert s.reason == "malformed string in robots[0].robot: its 7 bytes do not end in the terminating NUL"
        raw.publish(channels.reset("fgrl"), raw_reset_with_name(b"bad\0bot\0"))
        s = status_of_kind(c, msgs.sim_status_t.RESET_REJECTED)
        assert s.reason == "malformed string in robots[0].robot: it holds a NUL before its end"
        status = c.wait_status(msgs.sim_status_t.HEARTBEAT, 3.0)
        assert "badbot" not in status.robots and status.rejected_resets >= 2


def test_a_rejected_command_is_answered_with_the_reason(sim, lcm_bus):
    with SimClient("r0", lcm_url=lcm_bus) as c:
        obs = c.reset(reset_message(WorldSpec(robots=[RobotStart("r0", 5, 5, 0, goal=(9, 9))]), episode_id=31, seed=0))
        zero = msgs.velocity_command_t()  # zero-initialised: hold_steps 0
        zero.robot, zero.answers_seq, zero.v = "r0", obs.seq, 0.5
        c.lc.publish(channels.command("fgrl", "r0"), zero.encode())
        s = status_of_kind(c, msgs.sim_status_t.COMMAND_REJECTED)
        assert list(s.robots) == ["r0"] and "hold_steps 0 is outside [1, 64]" in s.reason
        assert "zero-initialised" in s.reason
        nan = msgs.velocity_command_t()
        nan.robot, nan.answers_seq, nan.hold_steps, nan.v = "r0", obs.seq, 1, float("nan")
        time.sleep(1.1)  # one answer per robot and second
        c.lc.publish(channels.command("fgrl", "r0"), nan.encode())
        assert status_of_kind(c, msgs.sim_status_t.COMMAND_REJECTED).reason == "command for robot 'r0': v is not finite"
        assert c.step(0.5, 0.0).seq == obs.seq + 1  # a proper command still steps it


def test_a_world_nobody_steps_ends_after_the_world_timeout(sim_factory, lcm_bus):
    sim_factory("--world-timeout", "1")
    with SimClient("idle", lcm_url=lcm_bus) as c:
        c.reset(reset_message(WorldSpec(robots=[RobotStart("idle", 5, 5, 0, goal=(9, 9))]), episode_id=41, seed=0))
        end = time.monotonic() + 15
        status = None
        while time.monotonic() < end:
            status = c.wait_status(msgs.sim_status_t.HEARTBEAT, 3.0)
            if status is not None and status.expired_worlds == 1:
                break
        assert status is not None and status.expired_worlds == 1
        assert status.num_worlds == 0 and "idle" not in status.robots


def test_a_c_client_drives_the_simulator_as_the_python_client_does(sim, lcm_bus):
    # The C program builds its world from its arguments: a robot at (5, 5, 0), goal (9, 9), a disc at (7, 5).
    args = ["fgrl", "c0", "100", "0.5", "0.1", "5", "5", "0", "9", "9", "7", "5", "0.3"]
    done = subprocess.run([str(paths.c_client_binary()), lcm_bus, *args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    c_result = json.loads(done.stdout.strip().splitlines()[-1])
    assert c_result["steps"] == 100
    spec = WorldSpec(robots=[RobotStart("p0", 5.0, 5.0, 0.0, goal=(9.0, 9.0))], obstacles=[Circle((7.0, 5.0), 0.3)])
    with SimClient("p0", lcm_url=lcm_bus) as c:
        obs = c.reset(reset_message(spec, episode_id=51, seed=0))
        for _ in range(100):
            obs = c.step(0.5, 0.1)
    assert (c_result["x"], c_result["y"], c_result["yaw"]) == (obs.x, obs.y, obs.yaw)  # to the bit


# -- every row of docs/simulator.md's "Limits and rules", each answered with the field named ----------


def _robot(name: str = "r0", x: float = 5.0, y: float = 5.0, goal=(9.0, 9.0)) -> RobotStart:
    return RobotStart(name, x, y, 0.0, goal=goal)


def _world(*obstacles, robots=None, arena: Arena | None = None) -> bytes:
    spec = WorldSpec(robots=[_robot()] if robots is None else robots, obstacles=list(obstacles), arena=arena or Arena())
    return reset_message(spec, episode_id=ROW_EPISODE, seed=0).encode()


def _with_counts(obstacles: int | None = None, robots: int | None = None, cut: int | None = None) -> bytes:
    """A valid one-circle reset whose count fields are forged, or cut short: what a broken encoder sends."""
    data = bytearray(_world(Circle((2.0, 2.0), 0.3)))
    at = 8 + 8 + 8 + 8 + 4 * 8  # fingerprint, utime, episode_id, seed, the arena
    if obstacles is not None:
        data[at : at + 4] = obstacles.to_bytes(4, "big", signed=True)
    if robots is not None:
        at += 4 + 1 + 8 + 4 + 16  # past the circle
        data[at : at + 4] = robots.to_bytes(4, "big", signed=True)
    return bytes(data[:cut])


def _named(name: bytes) -> bytes:
    """The reset with its robot's name as these bytes, the length field as sent."""
    data = _world(robots=[_robot("XXXXXXX")])
    at = data.index(b"XXXXXXX\0")
    return data[: at - 4] + len(name).to_bytes(4, "big") + name + data[at + 8 :]


ROW_EPISODE = 77
SQUARE = [(1.0, 1.0), (2.0, 1.0), (2.0, 2.0), (1.0, 2.0)]
RULES = {
    # robot name: 1 to 64 bytes, no '/', space, tab or newline, not SIM or FL; unique in its world
    "name empty": (_world(robots=[_robot("")]), r"robots\[0\]\.robot: '' is not a robot name"),
    "name 65 bytes": (_world(robots=[_robot("r" * 65)]), r"robots\[0\]\.robot: 'r{65}' is not a robot name"),
    **{
        f"name with {c!r}": (_world(robots=[_robot(f"a{c}b")]), rf"robots\[0\]\.robot: 'a{shown}b' is not a robot name")
        for c, shown in (("/", "/"), (" ", " "), ("\t", r"\\x09"), ("\n", r"\\x0a"))
    },  # fmt: skip
    "name SIM": (_world(robots=[_robot("SIM")]), r"robots\[0\]\.robot: 'SIM' is not a robot name"),
    "name FL": (_world(robots=[_robot("FL")]), r"robots\[0\]\.robot: 'FL' is not a robot name"),
    "name twice": (_world(robots=[_robot("r0"), _robot("r0", x=2.0)]), r"robot 'r0': named twice"),
    "no robot": (_world(robots=[]), r"a world needs at least one robot"),
    "65 robots": (
        _world(robots=[_robot(f"r{k}", x=0.5 + (k % 9), y=0.5 + (k // 9)) for k in range(65)]),
        r"too many robots in one world \(65 > 64\)",
    ),
    # strings on the wire: the terminating NUL counted in the length, none inside
    "name of length 0": (_named(b""), r"malformed string in robots\[0\]\.robot: its length is 0"),
    "name without its NUL": (_named(b"r0X"), r"malformed string in robots\[0\]\.robot: its 3 bytes do not end"),
    "name with a NUL inside": (_named(b"r\0x\0"), r"malformed string in robots\[0\]\.robot: it holds a NUL"),
    # counts: what the bytes can hold, or an answer naming the count
    "obstacle count too large": (
        _with_counts(obstacles=1 << 28),
        r"malformed reset: num_obstacles 268435456 does not fit",
    ),
    "obstacle count negative": (_with_counts(obstacles=-1), r"malformed reset: num_obstacles -1 does not fit"),
    "robot count too large": (_with_counts(robots=1 << 20), r"malformed reset: num_robots 1048576 does not fit"),
    "cut short": (_with_counts(cut=100), r"malformed reset: the message is cut short"),
    # vertices
    "convex polygon of 2": (_world(ConvexPolygon(SQUARE[:2])), r"obstacle 0: convex polygon has 2 vertices"),
    "convex polygon of 9": (
        _world(ConvexPolygon([(2 + math.cos(k * 0.69), 2 + math.sin(k * 0.69)) for k in range(9)])),
        r"obstacle 0: convex polygon has 9 vertices",
    ),
    "closed loop of 2": (_world(ClosedLoop(SQUARE[:2])), r"obstacle 0: closed loop has 2 vertices"),
    "closed loop of 1025": (
        _world(
            ClosedLoop(
                [(2 + math.cos(k * 2 * math.pi / 1025), 2 + math.sin(k * 2 * math.pi / 1025)) for k in range(1025)]
            )
        ),  # fmt: skip
        r"obstacle 0: closed loop has 1025 vertices",
    ),
    "vertex not finite": (
        _world(ConvexPolygon([(1.0, 1.0), (2.0, math.nan), (2.0, 2.0)])),
        r"obstacle 0: vertex 1 is not finite",
    ),
    "vertex beyond 10 km": (
        _world(ConvexPolygon([(1.0, 1.0), (2e4, 1.0), (2.0, 2.0)])),
        r"obstacle 0: vertex 1 .* beyond 10000 m",
    ),
    "edge under 5 mm": (
        _world(ConvexPolygon([(1.0, 1.0), (1.004, 1.0), (2.0, 2.0)])),
        r"obstacle 0: edge 0 is shorter than 0.005 m",
    ),
    "circle under 5 mm": (_world(Circle((2.0, 2.0), 0.004)), r"obstacle 0: circle radius must be in \[0.005, 1000\] m"),
    # arena
    "arena not finite": (_world(arena=Arena(max_x=math.inf)), r"arena bounds must be finite and within 1e4 m"),
    "arena beyond 10 km": (_world(arena=Arena(max_x=2e4)), r"arena bounds must be finite and within 1e4 m"),
    "arena too narrow": (_world(arena=Arena(max_x=0.05)), r"arena must be at least 0.1 m wide and high"),
    # start pose
    "start not finite": (_world(robots=[_robot(x=math.nan)]), r"robot 'r0': start pose \(x, y, yaw\) is not finite"),
    "start outside the arena": (_world(robots=[_robot(x=9.9)]), r"robot 'r0': start pose is outside the arena"),
    "start on an obstacle": (_world(Circle((5.0, 5.3), 0.3)), r"robot 'r0': start pose is inside or touching"),
    "start on another robot": (
        _world(robots=[_robot("r0"), _robot("r1", x=5.3)]),
        r"robot 'r1': start pose overlaps robot 'r0'",
    ),
    "start inside a loop": (
        _world(ClosedLoop([(3.0, 3.0), (7.0, 3.0), (7.0, 7.0), (3.0, 7.0)])),
        r"start pose is inside a closed-loop",
    ),
    # goal
    "goal not finite": (
        _world(robots=[_robot(goal=(math.nan, 9.0))]),
        r"robot 'r0': goal \(goal_x, goal_y\) is not finite",
    ),
    "goal on the wall": (_world(robots=[_robot(goal=(10.0, 9.0))]), r"robot 'r0': goal is outside the arena"),
}


@pytest.mark.parametrize("rule", sorted(RULES))
def test_each_rule_of_the_table_is_answered_naming_the_field(sim, lcm_bus, rule):
    data, reason = RULES[rule]
    raw = lcm.LCM(lcm_bus)
    with SimClient("watcher", lcm_url=lcm_bus) as c:
        before = status_of_kind(c, msgs.sim_status_t.HEARTBEAT).rejected_resets
        raw.publish(channels.reset("fgrl"), data)
        answer = c.wait_status(msgs.sim_status_t.RESET_REJECTED, 5.0, episode_id=ROW_EPISODE)
        assert answer is not None, f"no answer to a reset breaking '{rule}'"
        assert re.search(reason, answer.reason), answer.reason
        after = status_of_kind(c, msgs.sim_status_t.HEARTBEAT)
        assert after.rejected_resets == before + 1 and after.decode_errors == 0


def test_too_many_obstacles_is_answered(sim, lcm_bus):
    data = _world(*[Circle((0.3 + 0.09 * (k % 100), 0.3 + 0.09 * (k // 100)), 0.02) for k in range(10_001)])
    raw = lcm.LCM(lcm_bus)
    with SimClient("watcher", lcm_url=lcm_bus) as c:
        status_of_kind(c, msgs.sim_status_t.HEARTBEAT)
        if c.max_reset_bytes < len(data):
            pytest.skip(f"this host's socket buffer carries {c.max_reset_bytes} bytes, the reset is {len(data)}")
        raw.publish(channels.reset("fgrl"), data)
        answer = c.wait_status(msgs.sim_status_t.RESET_REJECTED, 5.0, episode_id=ROW_EPISODE)
        assert answer is not None and "too many obstacles (10001 > 10000)" in answer.reason


def test_a_first_reset_too_large_gets_the_answer_later_ones_get(sim, lcm_bus):
    """The limit comes with the simulator's statuses: a client that resets at once waits for one."""
    with SimClient("probe", lcm_url=lcm_bus) as probe:
        limit = status_of_kind(probe, msgs.sim_status_t.HEARTBEAT).max_reset_bytes
    loops = limit // (1000 * 16) + 1  # closed loops of 1000 vertices, 16 bytes each: just past the limit
    ring = [(5 + 4 * math.cos(k * 2 * math.pi / 1000), 5 + 4 * math.sin(k * 2 * math.pi / 1000)) for k in range(1000)]
    message = reset_message(WorldSpec(robots=[_robot()], obstacles=[ClosedLoop(ring)] * loops), episode_id=5, seed=0)
    size = len(message.encode())
    for _ in range(2):  # a fresh client's first reset, then the same client again
        with SimClient("r0", lcm_url=lcm_bus) as c:
            assert c.max_reset_bytes is None
            with pytest.raises(ResetRejected, match=rf"the reset is {size} bytes, more than the {limit} bytes"):
                c.reset(message)
            with pytest.raises(ResetRejected, match=rf"the reset is {size} bytes, more than the {limit} bytes"):
                c.reset(message)
