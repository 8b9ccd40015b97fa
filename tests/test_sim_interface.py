"""The simulator's interface where an outside client finds its edges (docs/simulator.md, "Limits and rules").

The largest worlds, a rejection from every layer counted, strings refused rather than cut,
a rejected command answered where the client can hear it, worlds that end when nobody
steps them, and a client in C built from lcm-gen's C bindings.
"""

from __future__ import annotations

import json
import subprocess
import time

import lcm
import pytest

from fgrl import paths
from fgrl.sim.client import ResetRejected, SimClient
from fgrl.sim.world import Circle, ConvexPolygon, RobotStart, WorldSpec, reset_message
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
