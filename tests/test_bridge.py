"""fgrl-bridge without hardware: a ROS 2 peer over DDS, and LDS-01 + OpenCR emulators on pseudo-terminals.

Every test runs on a private network namespace (the lcm_bus fixture), so DDS discovery
and LCM stay inside it.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from robot_emulators import BusListener, Lds01Emulator, OpenCrEmulator, Pty, ring, wait_for
from sim_trial import sim_trial

from fgrl.process import Child
from fgrl_deploy import dxl
from fgrl_deploy.conventions import BURGER, PAPER, to_robot

BRIDGE = [sys.executable, "-m", "fgrl_deploy.bridge"]


@pytest.mark.parametrize("stamped", [False, True], ids=["humble-twist", "jazzy-twiststamped"])
def test_ros2_bridge_converts_both_ways_with_the_safety_rules(lcm_bus, tmp_path, stamped, ros2_robot):
    robot = ros2_robot("tb3_0", 11, stamped)
    log = tmp_path / "bridge.log"
    # Neither --namespace (the robot's name is the default) nor --stamped (auto follows the robot's type).
    args = ["--robot", "tb3_0", "--transport", "ros2", "--domain-id", "11",
            "--lcm-url", lcm_bus, "--status-every", "0.3"]  # fmt: skip
    bridge = Child([*BRIDGE, *args], stderr=log.open("w"))
    bus = BusListener(lcm_bus, "tb3_0")
    try:
        # An obstacle inside the last beam's sector only (86-94 degrees): both beam models see it there alone.
        left = ring(lambda a: 0.8 if 88 <= a <= 92 else (0.0 if a == 180 else 3.0))
        assert wait_for(lambda: bool(bus.scans), 20, step=lambda: (robot.publish(left), bus.pump(0.1)))
        s, o = bus.scans[-1], bus.odoms[-1]
        assert s.seq == o.seq and s.num_ranges == 24 and s.angle_min == pytest.approx(-math.pi / 2)
        assert s.ranges[-1] == pytest.approx(0.8) and np.allclose(s.ranges[:-1], 3.0)
        assert (o.x, o.yaw) == pytest.approx((1.2, 0.5), abs=1e-6)
        assert (o.v, o.w) == pytest.approx((0.5, 1.5))  # robot units / k (k = 0.22 for a Burger)

        bus.command(1.0, -1.0)  # training units: full speed, full right turn
        assert wait_for(lambda: robot.received(), 5)
        assert robot.commands[-1] == pytest.approx(to_robot(1.0, -1.0, PAPER, BURGER))  # wheels at 0.22 m/s

        bus.command(1.0, 0.0, prefix="other-run")  # another run's command: refused
        blocked = ring(lambda a: 0.2 if a < 10 or a > 350 else 3.0)  # something 0.2 m ahead
        for _ in range(5):
            robot.publish(blocked)
            bus.pump(0.05)
        n = len(robot.received())
        bus.command(1.0, 0.5)
        assert wait_for(lambda: len(robot.received()) > n, 5)
        assert robot.commands[-1] == pytest.approx((0.0, to_robot(1.0, 0.5, PAPER, BURGER)[1]))  # turning allowed
        # the deadman: scans keep coming but no command for 0.5 s, and the robot gets a zero
        n = len(robot.received())
        assert wait_for(lambda: len(robot.received()) > n, 3, step=lambda: (robot.publish(blocked), bus.pump(0.05)))
        assert robot.commands[-1] == (0.0, 0.0)
        assert wait_for(lambda: "foreign_prefix_commands 1" in log.read_text(), 3)
        assert wait_for(lambda: "emergency_stops 1" in log.read_text() and "deadman_stops" in log.read_text(), 3)
    finally:
        assert bridge.stop() == 0
    assert robot.received()[-1] == (0.0, 0.0)  # zero on exit


def test_serial_bridge_against_lds01_and_opencr_emulators(lcm_bus, tmp_path):
    lidar_pty, opencr_pty = Pty(tmp_path / "lidar"), Pty(tmp_path / "opencr")
    geometry = lambda a: 800 if 88 <= a <= 92 else (0 if 175 <= a <= 185 else 3000)  # noqa: E731
    lidar, opencr = Lds01Emulator(lidar_pty, geometry), OpenCrEmulator(opencr_pty)
    lidar.start()
    opencr.start()
    log = tmp_path / "bridge.log"
    bridge = Child(
        [*BRIDGE, "--robot", "tb3_1", "--transport", "serial", "--lidar-port", str(lidar_pty.link),
         "--opencr-port", str(opencr_pty.link), "--lcm-url", lcm_bus, "--status-every", "0.3"],
        stderr=log.open("w"),
    )  # fmt: skip
    bus = BusListener(lcm_bus, "tb3_1")
    try:
        assert wait_for(lambda: len(bus.scans) >= 2, 20, step=lambda: bus.pump(0.1)), log.read_text()
        s = bus.scans[-1]
        assert s.ranges[-1] == pytest.approx(0.8) and np.allclose(s.ranges[:-1], 3.0)
        assert (dxl.TORQUE_ENABLE, b"\x01") in opencr.writes
        # No heartbeat while stopped (the firmware's own timeout then backs every stop up)...
        assert opencr.values_written(dxl.HEARTBEAT) == []
        # ... and a changing one while driving (one write per 100 ms: waited for, a loaded machine may be slow).
        beats = lambda: len(set(opencr.values_written(dxl.HEARTBEAT)))  # noqa: E731
        assert wait_for(lambda: beats() >= 3, 20, step=lambda: (bus.command(0.2, 0.0), bus.pump(0.05)))

        per_metre = 4096 / (2 * math.pi * 0.033)
        opencr.set_ticks(round(per_metre), round(per_metre))  # both wheels rolled one metre
        assert wait_for(lambda: bus.odoms and bus.odoms[-1].x > 0.99, 10, step=lambda: bus.pump(0.1))
        assert bus.odoms[-1].x == pytest.approx(1.0, abs=0.01)

        bus.command(0.5, 0.5)  # training units -> 0.11 m/s, 0.11 rad/s -> registers 11, 11
        assert wait_for(lambda: (11, 11) in opencr.velocity_writes(), 5)
        opencr.corrupt_next_status = True  # one bad status packet: survived
        assert wait_for(lambda: opencr.velocity_writes()[-1] == (0, 0), 3)  # the deadman
        assert wait_for(lambda: "opencr_bad_status" in log.read_text() or "deadman_stops" in log.read_text(), 5)

        # The LiDAR's port vanishes: counted, motors zeroed; it comes back: scans again.
        lidar.paused = True
        lidar_pty.close()
        assert wait_for(lambda: "lidar_disconnects 1" in log.read_text(), 10), log.read_text()
        lidar_pty.open()
        lidar.paused = False
        n = len(bus.scans)
        assert wait_for(lambda: len(bus.scans) > n + 1, 20, step=lambda: bus.pump(0.1)), log.read_text()
        text = log.read_text()
        assert "lidar_bad_sync" in text and bridge.alive()
        # The emulator's packet that fails its checksum reads 0.3 m (to the robot's front right): never seen.
        assert wait_for(lambda: re.search(r"lidar_bad_checksum [1-9]", log.read_text()) is not None, 10)
        assert all(min(scan.ranges) >= 0.8 - 1e-6 for scan in bus.scans)
    finally:
        assert bridge.stop() == 0
        lidar.running = opencr.running = False
    assert opencr.velocity_writes()[-1] == (0, 0)
    assert opencr.writes[-1] == (dxl.TORQUE_ENABLE, b"\x00")  # torque off on exit


def test_field_trial_in_the_simulator_end_to_end(lcm_bus, tmp_path):
    import json

    import torch

    from fgrl.rl.config import TD3Config
    from fgrl.rl.networks import Actor
    from fgrl.rl.torch_policy import save_policy
    from fgrl.task.config import TaskConfig

    torch.manual_seed(0)
    policy = tmp_path / "policy.pt"
    # A policy that sees its last decisions (TaskConfig.history): the driver keeps them as training did.
    task = TaskConfig(history=3, history_stride=2)
    save_policy(policy, Actor(task.observation_size, 2, TD3Config().hidden), task, TD3Config().hidden)
    out = tmp_path / "trial"
    summary = sim_trial(out, lcm_bus, "--policy", str(policy), "--trials", "3", "--max-steps", "150")
    assert summary["trials"] == 3 and summary["robot_runs"] == 6 and summary["mode"] == "sim"
    rates = [summary[f"{o}_rate"] for o in ("success", "collision", "timeout", "error")]
    assert sum(rates) == pytest.approx(1.0)
    records = [json.loads((out / f"trial-{k:02d}.json").read_text()) for k in range(3)]
    # A drive that errs says why (a lockstep world waits for a slow peer, so only a dead simulator may end one).
    assert summary["error_rate"] == 0, [r for rec in records for r in rec["robots"].values()]
    from fgrl.logs.mcap_export import read_log

    for record in records:
        assert set(record["robots"]) == {"tb3_0", "tb3_1"}
        for r in record["robots"].values():
            assert r["outcome"] in ("success", "collision", "timeout") and 0 < r["steps"] <= 150
        channels = {c for _, c, _ in read_log(out / record["log"])}
        assert {"fgrl/tb3_0/CMD", "fgrl/tb3_1/SCAN", "fgrl/SIM/RESET"} <= channels  # the trial's whole bus


def test_the_readmes_first_command_turns_the_wheels_of_an_emulated_burger(lcm_bus, tmp_path):
    """deploy/README.md step 4's first command, wheels lifted: `fgrl-drive --clock realtime --goal 1 0
    --max-seconds 5` with the shipped model through a serial bridge on emulated boards. The wheels
    are commanded to drive forward (their mean speed: the policy may steer a little, one wheel slower
    or just behind), the drive ends by its time limit with one JSON line, and the wheels stop."""
    lidar_pty, opencr_pty = Pty(tmp_path / "lidar"), Pty(tmp_path / "opencr")
    lidar, opencr = Lds01Emulator(lidar_pty, lambda a: 3000), OpenCrEmulator(opencr_pty)  # an empty floor
    lidar.start()
    opencr.start()
    bridge = Child([*BRIDGE, "--robot", "tb3_0", "--transport", "serial", "--lidar-port", str(lidar_pty.link),
                    "--opencr-port", str(opencr_pty.link), "--lcm-url", lcm_bus],
                   stderr=(tmp_path / "bridge.log").open("w"))  # fmt: skip
    try:
        drive = subprocess.run([sys.executable, "-m", "fgrl_deploy.drive", "--robot", "tb3_0", "--clock", "realtime",
                                "--goal", "1", "0", "--max-seconds", "5", "--lcm-url", lcm_bus],
                               capture_output=True, text=True, timeout=60)  # fmt: skip
        assert drive.returncode == 0, drive.stderr + (tmp_path / "bridge.log").read_text()
        result = json.loads(drive.stdout.splitlines()[-1])
        assert result["outcome"] == "timeout" and result["wall_s"] >= 5.0  # lifted wheels: odometry stands still
        forward = [(left, right) for left, right in opencr.velocity_writes() if left + right > 0]
        assert forward, opencr.velocity_writes()[-10:]
        assert wait_for(lambda: opencr.velocity_writes()[-1] == (0, 0), 5)  # stopped when the drive ended
    finally:
        assert bridge.stop() == 0
        lidar.running = opencr.running = False
