"""fgrl-sim as a process, driven over LCM on a private bus."""

from __future__ import annotations

import hashlib
import math
import signal
import subprocess
import time

import lcm
import numpy as np
import pytest
from geometry_oracle import expected_scan

from fgrl import paths
from fgrl.sim.client import ResetRejected, SimClient, SimulatorConflict, SimulatorSilent
from fgrl.sim.world import Circle, ClosedLoop, ConvexPolygon, RobotStart, WorldSpec, reset_message
from fgrl.task.config import MAX_RAYS_PER_BEAM
from fgrl.transport import channels, msgs

EXACT = 1e-4  # [m]

OBSTACLES = (
    Circle((7.0, 5.0), 0.5),
    ConvexPolygon([(3.0, 6.5), (4.0, 6.5), (4.0, 7.5), (3.0, 7.5)]),
    ClosedLoop([(6, 1), (8, 1), (8, 3), (7.5, 3), (7.5, 1.5), (6.5, 1.5), (6.5, 3), (6, 3)]),
)


def one_robot(name="r0", x=5.0, y=5.0, yaw=0.0, obstacles=OBSTACLES):
    return WorldSpec(robots=[RobotStart(name, x, y, yaw, goal=(9.0, 9.0))], obstacles=obstacles)


def latest_status(client: SimClient, timeout_s=3.0):
    """The next heartbeat, after everything sent before this call was handled."""
    client.wait_status(msgs.sim_status_t.HEARTBEAT, timeout_s)  # may predate our messages
    status = client.wait_status(msgs.sim_status_t.HEARTBEAT, timeout_s)
    assert status is not None, "the simulator stopped sending heartbeats"
    return status


def test_help_documents_every_option(lcm_bus):
    done = subprocess.run([str(paths.sim_binary()), "--help"], capture_output=True, text=True)
    assert done.returncode == 0
    for option in [
        "--lcm-url",
        "--prefix",
        "--clock",
        "--rate",
        "--deadman",
        "--profile",
        "--radius",
        "--v-max",
        "--w-max",
        "--beams",
        "--fov",
        "--range-min",
        "--range-max",
        "--noise-std",
        "--dropout",
        "--rays-per-beam",
        "--heartbeat",
        "--verbose",
        "--robots",
        "--help",
        "--version",
    ]:
        assert option in done.stdout, option
    # The agents' task assumes the simulator's LiDAR model: a policy records it, fgrl-eval replays it.
    from fgrl.task.config import TaskConfig

    assert f"(default: {TaskConfig().rays_per_beam};" in " ".join(done.stdout.split())


@pytest.mark.parametrize(
    "args, message",
    [
        (["--bogus"], "unknown option --bogus"),
        (["--clock", "sometimes"], "--clock is lockstep or realtime"),
        (["--beams", "2.5"], "--beams must be an integer"),
        (["--rays-per-beam", "0"], f"--rays-per-beam must be an integer in [1, {MAX_RAYS_PER_BEAM}]"),
        (["--rays-per-beam", str(MAX_RAYS_PER_BEAM + 1)], "--rays-per-beam must be an integer in"),
        (["--rate", "nan"], "--rate needs a finite number"),
        (["--profile", "tank"], "unknown --profile 'tank'"),
        (["--range-min", "5"], "range_min"),
        (["stray"], "unexpected argument 'stray'"),
        (["--robots", "a,,b"], "--robots needs comma-separated robot names"),
    ],
)
def test_bad_flags_are_refused_clearly(lcm_bus, args, message):
    done = subprocess.run([str(paths.sim_binary()), *args], capture_output=True, text=True, timeout=10)
    assert done.returncode == 2
    assert message in done.stderr


def test_scan_matches_geometry_and_robot_drives(sim, lcm_bus):
    spec = one_robot(yaw=0.3)
    with SimClient("r0", lcm_url=lcm_bus) as c:
        obs = c.reset(reset_message(spec, episode_id=1, seed=0))
        assert obs.ranges.shape == (24,)
        assert obs.angle_min == pytest.approx(-math.pi / 2)
        assert obs.angle_increment == pytest.approx(math.pi / 23)
        np.testing.assert_allclose(obs.ranges, expected_scan(spec, 5.0, 5.0, 0.3), atol=EXACT)
        assert (obs.x, obs.y) == pytest.approx((5.0, 5.0))
        for _ in range(30):  # one second at 0.3 m/s
            obs = c.step(0.3, 0.0)
        assert obs.x == pytest.approx(5.0 + 0.3 * math.cos(0.3), abs=2e-3)
        assert obs.y == pytest.approx(5.0 + 0.3 * math.sin(0.3), abs=2e-3)
        assert obs.v == pytest.approx(0.3, abs=1e-4)
        np.testing.assert_allclose(obs.ranges, expected_scan(spec, obs.x, obs.y, obs.yaw), atol=EXACT)
        assert obs.utime == round(obs.seq * 1e6 / 30)  # the simulation's own clock


def test_lockstep_waits_for_a_lost_command(sim, lcm_bus):
    with SimClient("r0", lcm_url=lcm_bus, timeout_s=0.2, retries=1) as c:
        first = c.reset(reset_message(one_robot(), episode_id=1, seed=0))
        # The command never left: the world must not advance on its own.
        with pytest.raises(SimulatorSilent):
            c.observe(timeout_s=0.5)
        c.send_command(0.5, 0.0)
        nxt = c.observe(timeout_s=5.0)
        assert nxt.seq == first.seq + 1


def test_a_repeated_command_republishes_and_does_not_step_twice(sim, lcm_bus):
    with SimClient("r0", lcm_url=lcm_bus) as c:
        start = c.reset(reset_message(one_robot(obstacles=()), episode_id=1, seed=0))
        c.send_command(1.0, 0.0)
        a = c.observe(timeout_s=5.0)
        c.send_command(1.0, 0.0, answers_seq=start.seq)  # as if observation a was lost
        again = c.wait_for(a.seq, 5.0)
        assert again is not None, "the repeated command got no republished observation"
        assert (again.x, again.y) == (a.x, a.y)
        np.testing.assert_array_equal(again.ranges, a.ranges)
        after = c.step(1.0, 0.0)
        assert after.seq == a.seq + 1
        assert after.x - a.x == pytest.approx(a.x - start.x, abs=1e-4)  # one step, not two
        status = latest_status(c)
        assert status.republished_observations >= 1
        assert status.robot_steps == 2


def test_two_robots_in_one_world_see_each_other_and_lockstep_waits(sim, lcm_bus):
    spec = WorldSpec(
        robots=[RobotStart("a", 3.0, 5.0, 0.0, goal=(9, 9)), RobotStart("b", 5.0, 5.0, math.pi, goal=(1, 1))]
    )
    msg = reset_message(spec, episode_id=5, seed=0)
    with SimClient("a", lcm_url=lcm_bus) as a, SimClient("b", lcm_url=lcm_bus, timeout_s=0.3, retries=1) as b:
        oa = a.reset(msg)
        ob = b.reset(msg)  # the same reset again: acknowledged, not rebuilt
        assert ob.seq == oa.seq
        np.testing.assert_allclose(oa.ranges, expected_scan(spec, 3.0, 5.0, 0.0, other_robots=[(5.0, 5.0)]), atol=EXACT)
        np.testing.assert_allclose(
            ob.ranges, expected_scan(spec, 5.0, 5.0, math.pi, other_robots=[(3.0, 5.0)]), atol=EXACT
        )
        assert min(oa.ranges) < 2.0 and min(ob.ranges) < 2.0  # each sees the other
        a.send_command(0.5, 0.0)
        with pytest.raises(SimulatorSilent):  # b has not answered: nobody moves
            a.observe(timeout_s=0.5)
        b.send_command(0.5, 0.0)
        oa2, ob2 = a.observe(timeout_s=5.0), b.observe(timeout_s=5.0)
        assert oa2.seq == ob2.seq == oa.seq + 1
        assert oa2.x > 3.0 and ob2.x < 5.0


def test_bad_input_is_counted_and_answered_and_the_simulator_keeps_serving(sim, lcm_bus):
    raw = lcm.LCM(lcm_bus)
    with SimClient("r0", lcm_url=lcm_bus) as c:
        c.reset(reset_message(one_robot(), episode_id=1, seed=0))
        # Garbage and truncated messages on both input channels.
        valid = reset_message(one_robot(), episode_id=2, seed=0).encode()
        for payload in [b"", b"\x00" * 3, b"garbage" * 50, valid[: len(valid) // 2]]:
            raw.publish(channels.reset("fgrl"), payload)
            raw.publish(channels.command("fgrl", "r0"), payload)
        # A forged obstacle count that would make a naive decoder allocate gigabytes.
        forged = bytearray(valid)
        forged[64:68] = (1 << 28).to_bytes(4, "big")
        raw.publish(channels.reset("fgrl"), bytes(forged))
        # Commands: not finite, for a robot in no world, for the wrong robot.
        c.send_command(float("nan"), 0.0)
        c.send_command(0.1, float("inf"))
        ghost = msgs.velocity_command_t()
        ghost.robot, ghost.answers_seq = "ghost", 0
        # A robot in no world has no command channel the simulator listens to by name: it hears
        # it by pattern, which on LCM's mpudpm learns the channel's port from the first message's
        # announcement and may miss that message. Sent until heard, each counted.
        for _ in range(20):
            raw.publish(channels.command("fgrl", "ghost"), ghost.encode())
            if latest_status(c).unknown_robot_messages:
                break
        ghost.robot = "other"
        raw.publish(channels.command("fgrl", "r0"), ghost.encode())
        status = latest_status(c)
        # 3 + 4 garbage and the wrong robot; the half reset and the forged count carry their episode
        # id and are rejected, answered (docs/simulator.md)
        assert status.decode_errors == 8
        assert status.rejected_resets == 2
        assert status.rejected_commands == 2
        assert status.unknown_robot_messages >= 1
        # Out-of-limit commands are clamped, and the robot still answers.
        obs = c.step(5.0, -7.0)
        assert obs.v == pytest.approx(1.0, abs=1e-4) and obs.w == pytest.approx(-1.0, abs=1e-4)
        assert latest_status(c).clamped_commands == 1


@pytest.mark.parametrize(
    "obstacle, start, goal, reason",
    [
        (ConvexPolygon([(1, 1), (3, 1), (2, 1.5), (3, 3), (1, 3)]), (5, 5), (9, 9), "not convex"),
        (
            ConvexPolygon([(math.cos(k), math.sin(k)) for k in np.linspace(0, 6, 9)]),
            (5, 5),
            (9, 9),
            "9 vertices",
        ),
        (Circle((5, 5), 0.5), (5, 5), (9, 9), "inside or touching"),
        (ClosedLoop([(3, 3), (7, 3), (7, 7), (3, 7)]), (5, 5), (9, 9), "inside a closed-loop"),
        (Circle((2, 2), 0.3), (5, 5), (11, 5), "goal is outside the arena"),
    ],
)
def test_bad_geometry_is_rejected_with_the_reason_and_other_worlds_go_on(sim, lcm_bus, obstacle, start, goal, reason):
    with SimClient("keeper", lcm_url=lcm_bus) as keeper, SimClient("r0", lcm_url=lcm_bus) as c:
        keeper.reset(reset_message(one_robot("keeper"), episode_id=100, seed=0))
        bad = WorldSpec(robots=[RobotStart("r0", *start, 0.0, goal=goal)], obstacles=[obstacle])
        with pytest.raises(ResetRejected, match=reason):
            c.reset(reset_message(bad, episode_id=7, seed=0))
        assert keeper.step(0.5, 0.0).seq > 0  # the other world is still served
        assert latest_status(keeper).rejected_resets == 1


def test_every_rejected_reset_is_counted_whichever_layer_rejects_it(sim, lcm_bus):
    with SimClient("keeper", lcm_url=lcm_bus) as keeper, SimClient("r0", lcm_url=lcm_bus) as c:
        keeper.reset(reset_message(one_robot("keeper"), episode_id=100, seed=0))
        unknown = reset_message(one_robot("r0", obstacles=[Circle((2, 2), 0.3)]), episode_id=7, seed=0)
        unknown.obstacles[0].kind = 99  # refused by the node, before any geometry
        with pytest.raises(ResetRejected, match="obstacle 0: unknown kind 99"):
            c.reset(unknown)
        nan_goal = WorldSpec(robots=[RobotStart("r0", 5.0, 5.0, 0.0, goal=(float("nan"), 9.0))], obstacles=[])
        with pytest.raises(ResetRejected, match=r"goal \(goal_x, goal_y\) is not finite"):  # names the field
            c.reset(reset_message(nan_goal, episode_id=8, seed=0))
        inside = WorldSpec(robots=[RobotStart("r0", 5.0, 5.0, 0.0, goal=(9, 9))], obstacles=[Circle((5, 5), 0.5)])
        with pytest.raises(ResetRejected, match="inside or touching"):  # refused by the simulation
            c.reset(reset_message(inside, episode_id=9, seed=0))
        assert latest_status(keeper).rejected_resets == 3


def trajectory_hash(lcm_bus, seed, episode_id, steps=150):
    """A reactive policy in a noisy world: the path depends on every scan."""
    with SimClient("r0", lcm_url=lcm_bus) as c:
        obs = c.reset(reset_message(one_robot(), episode_id=episode_id, seed=seed))
        h = hashlib.sha256()
        for _ in range(steps):
            r = obs.ranges
            obs = c.step(min(1.0, float(r[12]) / 3.5), float(np.clip(r[20] - r[3], -1, 1)))
            h.update(np.array([obs.x, obs.y, obs.yaw, obs.v, obs.w]).tobytes())
            h.update(obs.ranges.tobytes())
        return h.hexdigest()


def test_same_seed_same_trajectory_other_seed_diverges(sim_factory, lcm_bus):
    sim_factory("--noise-std", "0.03")
    first = trajectory_hash(lcm_bus, seed=1, episode_id=1)
    assert trajectory_hash(lcm_bus, seed=1, episode_id=2) == first
    assert trajectory_hash(lcm_bus, seed=2, episode_id=3) != first


def decision_hash(lcm_bus, seed, episode_id, *, hold: bool, decisions=50, steps=3):
    """The reactive policy deciding every `steps` steps: one held command, or `steps` commands."""
    with SimClient("r0", lcm_url=lcm_bus) as c:
        obs = c.reset(reset_message(one_robot(), episode_id=episode_id, seed=seed))
        h = hashlib.sha256()
        for _ in range(decisions):
            r = obs.ranges
            v, w = min(1.0, float(r[12]) / 3.5), float(np.clip(r[20] - r[3], -1, 1))
            if hold:
                c.step_async(v, w, hold_steps=steps)
                seen = [c.step_wait() for _ in range(steps)]
            else:
                seen = [c.step(v, w) for _ in range(steps)]
            for obs in seen:
                h.update(np.array([obs.seq, obs.x, obs.y, obs.yaw, obs.v, obs.w]).tobytes()[8:])
                h.update(obs.ranges.tobytes())
        return h.hexdigest()


def test_a_held_command_is_that_many_single_steps_bit_for_bit(sim_factory, lcm_bus):
    sim_factory("--noise-std", "0.03")
    single = decision_hash(lcm_bus, seed=1, episode_id=1, hold=False)
    assert decision_hash(lcm_bus, seed=1, episode_id=2, hold=True) == single
    assert decision_hash(lcm_bus, seed=2, episode_id=3, hold=True) != single


def test_a_hold_is_collected_step_by_step_and_its_misuse_is_refused(sim, lcm_bus):
    with SimClient("r0", lcm_url=lcm_bus) as c:
        start = c.reset(reset_message(one_robot(obstacles=()), episode_id=1, seed=0))
        for bad in (0, -1, msgs.velocity_command_t.MAX_HOLD_STEPS + 1):
            with pytest.raises(ValueError, match="hold_steps"):
                c.step_async(1.0, 0.0, hold_steps=bad)
        with pytest.raises(RuntimeError, match="no command in flight"):
            c.step_wait()
        c.step_async(1.0, 0.0, hold_steps=3)
        first = c.step_wait()
        with pytest.raises(RuntimeError, match="holds until observation"):
            c.step_async(0.0, 0.0)
        assert [first.seq, c.step_wait().seq, c.step_wait().seq] == [start.seq + k for k in (1, 2, 3)]
        with pytest.raises(RuntimeError, match="no command in flight"):
            c.step_wait()
        # The hold's last observation was lost: the same command again republishes it, no step.
        c.send_command(1.0, 0.0, answers_seq=start.seq, hold_steps=3)
        assert c.wait_for(start.seq + 3, 5.0) is not None
        assert c.step(0.0, 0.0).seq == start.seq + 4
        raw = msgs.velocity_command_t()
        raw.robot, raw.answers_seq, raw.hold_steps = "r0", start.seq + 4, 0  # a hold of nothing
        c.lc.publish(channels.command("fgrl", "r0"), raw.encode())
        status = latest_status(c)
        assert status.robot_steps == 4
        assert status.rejected_commands == 1
        assert status.republished_observations >= 1


def test_prefix_separates_runs(sim_factory, lcm_bus):
    sim_factory(prefix="runA")
    with SimClient("r0", lcm_url=lcm_bus, prefix="runB", timeout_s=0.2, retries=2) as other:
        with pytest.raises(SimulatorSilent):
            other.reset(reset_message(one_robot(), episode_id=1, seed=0))
    with SimClient("r0", lcm_url=lcm_bus, prefix="runA") as mine:
        assert mine.reset(reset_message(one_robot(), episode_id=1, seed=0)).seq >= 0


def test_two_simulators_split_the_robots_of_one_bus(sim_factory, lcm_bus):
    sim_factory("--robots", "a0,a1")
    sim_factory("--robots", "b0")
    for name in ("a0", "b0"):  # each robot is answered once, by its own simulator
        with SimClient(name, lcm_url=lcm_bus) as client:
            client.reset(reset_message(one_robot(name), episode_id=hash(name) & 0xFFFF, seed=0))
            assert client.step(0.5, 0.0).x > 5.0
    both = WorldSpec(
        robots=[RobotStart("a0", 2.0, 2.0, 0.0, goal=(9.0, 9.0)), RobotStart("b0", 8.0, 8.0, 0.0, goal=(1.0, 1.0))],
        obstacles=(),
    )
    with SimClient("a0", lcm_url=lcm_bus) as client:
        # both simulators answer, each naming the robot it lacks; whichever comes first
        with pytest.raises(ResetRejected, match="'(a0|b0)' is not simulated here .* cannot span two simulators"):
            client.reset(reset_message(both, episode_id=77, seed=0))
    with SimClient("c0", lcm_url=lcm_bus, timeout_s=0.2, retries=2) as nobody:
        with pytest.raises(SimulatorSilent):  # neither serves it, neither answers
            nobody.reset(reset_message(one_robot("c0"), episode_id=78, seed=0))


def test_two_simulators_serving_one_prefix_stop_and_say_so_and_split_ones_go_on(sim_factory, lcm_bus):
    """A simulator that hears another answering the same robots (another run on this bus and
    prefix) stops, exit 3, naming the prefix (whichever hears the other first; both when they
    hear each other at once); two that split the robots (--robots) go on."""
    split = [sim_factory("--robots", "a0", prefix="split"), sim_factory("--robots", "b0", prefix="split")]
    pair = [sim_factory(prefix="same"), sim_factory(prefix="same")]
    deadline = time.monotonic() + 30
    while all(s.alive() for s in pair) and time.monotonic() < deadline:
        time.sleep(0.05)
    stopped = [s for s in pair if not s.alive()]
    assert stopped and all(s.popen.returncode == 3 for s in stopped)
    assert all("another simulator" in open(s.log.name).read() and "serves prefix 'same'" in open(s.log.name).read()
               for s in stopped)  # fmt: skip
    heard = {}  # the split pair's heartbeats: each has heard the other several times over
    bus = lcm.LCM(lcm_bus)
    bus.subscribe(
        channels.status("split"),
        lambda _, d: heard.update(
            {msgs.sim_status_t.decode(d).instance: heard.get(msgs.sim_status_t.decode(d).instance, 0) + 1}
        ),
    )
    while (len(heard) < 2 or min(heard.values()) < 5) and time.monotonic() < deadline:
        bus.handle_timeout(100)
    assert len(heard) == 2 and min(heard.values()) >= 5 and all(s.alive() for s in split)


def test_a_client_that_hears_two_simulators_answer_for_its_robot_stops():
    """A simulator restarted is a new instance; one replaced that speaks again is a second
    simulator, and the client stops rather than mix two worlds' observations."""

    class NoBus:
        def subscribe(self, *_):
            return self

        def set_queue_capacity(self, *_):
            pass

    clock = iter(range(1, 10**6))

    def status(instance: int) -> bytes:
        s = msgs.sim_status_t()
        s.kind, s.instance, s.robots, s.num_robots = msgs.sim_status_t.HEARTBEAT, instance, ["r0"], 1
        s.clock, s.utime = "lockstep", next(clock)
        return s.encode()

    client = SimClient("r0", lc=NoBus())
    rng = np.random.default_rng(0)
    for instance in (11, 11, 11, *rng.integers(1, 2**62, size=300), 22, 22, 22):  # garbage, then a restart
        client._on_status("fgrl/SIM/STATUS", status(int(instance)))
    assert client.conflict is None
    client._on_status("fgrl/SIM/STATUS", status(11))  # the first one was alive all along
    assert "two simulators answer for robot 'r0' on prefix 'fgrl'" in client.conflict
    with pytest.raises(SimulatorConflict, match="two simulators"):
        client._pump(time.monotonic() + 0.1)  # every wait of reset, step and observe goes through it


def test_realtime_clock_steps_on_its_own_and_the_deadman_stops_the_robot(sim_factory, lcm_bus):
    sim_factory("--clock", "realtime", "--deadman", "0.5")
    with SimClient("r0", lcm_url=lcm_bus) as c:
        first = c.reset(reset_message(one_robot(obstacles=()), episode_id=1, seed=0))
        later = c.observe(timeout_s=5.0)
        assert later.seq > first.seq  # no command needed
        c.send_command(0.5, 0.0)
        speeds = []
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            speeds.append(c.observe(timeout_s=5.0).v)
            if any(v > 0.4 for v in speeds) and speeds[-1] == pytest.approx(0.0, abs=1e-6):
                break
        assert any(v == pytest.approx(0.5, abs=1e-4) for v in speeds), "the command never held"
        assert speeds[-1] == pytest.approx(0.0, abs=1e-6), "the deadman never stopped the robot"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_the_simulator_cleanly(sim_factory, lcm_bus, sig):
    child = sim_factory()
    with SimClient("r0", lcm_url=lcm_bus) as c:
        c.reset(reset_message(one_robot(), episode_id=1, seed=0))
        child.popen.send_signal(sig)
        assert child.popen.wait(10) == 0
        assert c.wait_status(msgs.sim_status_t.SHUTDOWN, 3.0) is not None


@pytest.mark.slow
def test_an_observation_lost_inside_a_hold_is_skipped_not_waited_for():
    """memq: LCM's in-process bus; this test plays the simulator, which lost seq + 1."""
    with SimClient("r0", lcm_url="memq://", timeout_s=0.2, retries=2) as c:
        c.seq = 10  # as after a reset whose first observation was seq 10
        c.step_async(0.5, 0.0, hold_steps=3)
        for seq in (12, 13):
            odom, scan = msgs.odometry_t(), msgs.laser_scan_t()
            odom.robot = scan.robot = "r0"
            odom.seq = scan.seq = seq
            scan.ranges, scan.num_ranges = [1.0] * 24, 24
            c.lc.publish(channels.odometry("fgrl", "r0"), odom.encode())
            c.lc.publish(channels.scan("fgrl", "r0"), scan.encode())
        assert [c.step_wait().seq, c.step_wait().seq] == [12, 13]
        with pytest.raises(RuntimeError, match="no command in flight"):
            c.step_wait()


def test_fgrl_sim_on_path_runs_the_built_simulator_or_says_how_to_build_it(tmp_path):
    import os
    import subprocess
    import sys

    wrapper = [sys.executable, "-c", "import sys; from fgrl.sim.process import main; sys.exit(main())"]
    shown = subprocess.run([*wrapper, "--help"], capture_output=True, text=True, timeout=30)
    assert shown.returncode == 0 and shown.stdout.startswith("usage: fgrl-sim")
    missing = subprocess.run([*wrapper, "--help"], capture_output=True, text=True, timeout=30,
                             env={**os.environ, "FGRL_SIM": str(tmp_path / "none")})  # fmt: skip
    assert missing.returncode == 2 and "is not built: run `make sim`" in missing.stderr
