"""The bridge's pure parts: scan and speed conventions, Protocol 2.0, LiDAR packets, odometry, safety."""

from __future__ import annotations

import dataclasses
import json
import math
import struct

import numpy as np
import pytest

from fgrl_deploy import dxl, lds
from fgrl_deploy.conventions import (
    BURGER,
    PAPER,
    WAFFLE_PI,
    SpeedLimits,
    policy_beams,
    time_scale,
    to_policy,
    to_robot,
    wheel_speeds,
)
from fgrl_deploy.odometry import BURGER_WHEELS, WheelOdometry, imu_yaw
from fgrl_deploy.safety import Deadman, SafetyConfig, blocked


# -- the scan convention ----------------------------------------------------------------
def full_scan(fn, n=360):
    """ranges[i] at i degrees counter-clockwise from +x, from a function of the angle [deg]."""
    return [fn(i * 360.0 / n) for i in range(n)]


def test_beam_order_direction_and_angles():
    # Each reading is its own angle in degrees /100: the beams must read -90, -82.2, ..., +90 degrees.
    ranges = full_scan(lambda a: ((a + 180) % 360 - 180) / 100 + 2.0)
    beams = policy_beams(ranges, 0.0, math.radians(1.0))
    expected = [2.0 + round(-90 + k * 180 / 23) / 100 for k in range(24)]
    assert beams == pytest.approx(expected, abs=1e-6)
    assert beams[0] < beams[12] < beams[23]  # beam 0 on the right, the last on the left


def test_an_obstacle_on_the_left_shows_in_the_last_beams_only():
    ranges = full_scan(lambda a: 0.8 if 80 <= a <= 100 else 3.0)
    beams = policy_beams(ranges, 0.0, math.radians(1.0))
    assert beams[-1] == pytest.approx(0.8) and beams[-2] == pytest.approx(0.8)
    assert np.allclose(beams[:-2], 3.0)


def test_no_return_values_and_clipping():
    ranges = full_scan(lambda a: 9.0)  # beyond range_max
    ranges[0] = 0.0  # LDS: 0 is no return
    ranges[90] = float("nan")
    ranges[270] = float("inf")
    ranges[360 - 45] = 0.05  # below the sensor's minimum
    beams = policy_beams(ranges, 0.0, math.radians(1.0), range_min=0.12)
    assert np.all(beams == np.float32(3.5))


def test_a_scan_starting_at_minus_pi_and_other_resolutions():
    # ROS-style scan from -pi with 720 readings: the same geometry must give the same beams.
    fn = lambda a: 1.0 + 0.5 * math.cos(math.radians(a))  # noqa: E731
    a = policy_beams(full_scan(fn), 0.0, math.radians(1.0))
    ranges = [fn(-180 + i * 0.5) for i in range(720)]
    b = policy_beams(ranges, -math.pi, math.radians(0.5))
    assert a == pytest.approx(b, abs=0.01)
    with pytest.raises(ValueError):
        policy_beams(ranges, 0.0, -0.01)  # clockwise order must be converted first
    with pytest.raises(ValueError):
        policy_beams([], 0.0, 0.1)


def test_a_partial_scan_reads_no_return_outside_its_field_of_view():
    ranges = [1.0] * 91  # 0..90 degrees only
    beams = policy_beams(ranges, 0.0, math.radians(1.0))
    assert np.allclose(beams[12:], 1.0) and np.allclose(beams[:12], 3.5)


def test_a_thin_post_between_beams_is_seen_only_with_sectors():
    # A post 2 degrees wide straight ahead, between beam 11 (-3.9 deg) and beam 12 (+3.9 deg).
    ranges = full_scan(lambda a: 1.0 if a <= 1 or a >= 359 else 3.0)
    nearest = policy_beams(ranges, 0.0, math.radians(1.0))
    sector = policy_beams(ranges, 0.0, math.radians(1.0), sector=True)
    assert np.allclose(nearest, 3.0)
    assert sector[11] == pytest.approx(1.0) and sector[12] == pytest.approx(1.0)
    assert np.allclose(np.delete(sector, [11, 12]), 3.0)


def test_sectors_skip_no_returns_and_match_nearest_on_a_smooth_scan():
    fn = lambda a: 1.0 + 0.5 * math.cos(math.radians(a))  # noqa: E731
    ranges = full_scan(fn)
    ranges[0] = 0.0  # no return straight ahead: the sector's other readings stand
    sector = policy_beams(ranges, 0.0, math.radians(1.0), sector=True)
    nearest = policy_beams(full_scan(fn), 0.0, math.radians(1.0))
    assert np.all(sector <= nearest + 1e-6)
    assert sector == pytest.approx(nearest, abs=0.04)  # 0.5 sin(4 deg) at most over half a sector
    partial = policy_beams([1.0] * 91, 0.0, math.radians(1.0), sector=True)
    assert np.allclose(partial[12:], 1.0) and np.allclose(partial[:11], 3.5)


# -- the speed convention ---------------------------------------------------------------
def test_speeds_keep_the_paths_curvature_and_the_robots_limits():
    k = time_scale(PAPER, BURGER)
    assert k == pytest.approx(0.22)
    assert to_robot(1.0, 0.0, PAPER, BURGER) == pytest.approx((0.22, 0.0))  # straight: full speed
    # The policy's own extreme (1, -1): 0.22 m/s with 0.22 rad/s asks the outer wheel for 0.2376 m/s,
    # 8% over the motor's top; both shrink together to bring it to 0.22, the curvature kept.
    v, w = to_robot(1.0, -1.0, PAPER, BURGER)
    assert max(abs(s) for s in wheel_speeds(v, w, 0.160)) == pytest.approx(0.22)
    assert v / w == pytest.approx(1.0 / -1.0)
    assert to_robot(-0.5, 0.0, PAPER, BURGER)[0] == 0.0  # never backwards
    assert to_policy(*to_robot(0.5, 0.3, PAPER, BURGER), PAPER, BURGER) == pytest.approx((0.5, 0.3))
    fast = SpeedLimits(2.0, 4.0)
    assert time_scale(PAPER, fast) == 1.0  # never faster than trained


def test_commands_outside_the_trained_range_are_clamped_to_it_first():
    # (1e6, 1e6) is the policy's corner (1, 1), not 0.22 m/s with 2.84 rad/s (twice a motor's top).
    assert to_robot(1e6, 1e6, PAPER, BURGER) == pytest.approx(to_robot(1.0, 1.0, PAPER, BURGER))
    # w = 5 turns no faster than the policy's top turn (1 rad/s in training, 0.22 on a Burger).
    assert to_robot(0.0, 5.0, PAPER, BURGER) == pytest.approx((0.0, 0.22))
    assert to_robot(0.0, -5.0, PAPER, BURGER) == pytest.approx((0.0, -0.22))


@pytest.mark.parametrize("robot", [BURGER, WAFFLE_PI], ids=["burger", "waffle_pi"])
def test_no_command_asks_a_wheel_for_more_than_its_motor_gives(robot):
    for v in np.linspace(-1.0, 3.0, 41):
        for w in np.linspace(-3.0, 3.0, 61):
            rv, rw = to_robot(float(v), float(w), PAPER, robot)
            assert max(abs(s) for s in wheel_speeds(rv, rw, robot.wheel_separation)) <= robot.v_max + 1e-12
            assert 0.0 <= rv and abs(rw) <= robot.w_max + 1e-12
            cv, cw = min(max(v, 0.0), 1.0), min(max(w, -1.0), 1.0)
            if rv > 1e-9 and abs(rw) > 1e-9:
                assert rv / rw == pytest.approx(cv / cw)  # the curvature of the clamped command


# -- Protocol 2.0 -----------------------------------------------------------------------
def test_crc_and_packets_match_the_reference_check_values():
    assert dxl.crc16(b"123456789") == 0xFEE8
    assert dxl.instruction(1, dxl.PING).hex() == "fffffd0001030001194e"
    assert dxl.read_instruction(200, 10, 172).hex() == "fffffd00c8070002" + "0a00ac00b62f"


def test_stuffing_round_trips_and_counts_in_the_length():
    params = b"\x00\xff\xff\xfd\x01"
    packet = dxl.write_instruction(200, 150, params)
    assert b"\xff\xff\xfd\xfd" in packet[7:]
    dxl_id, inst, got = dxl.parse(packet)
    assert (dxl_id, inst, got) == (200, dxl.WRITE, struct.pack("<H", 150) + params)
    assert struct.unpack_from("<H", packet, 5)[0] == len(packet) - 7


def test_malformed_packets_are_refused_and_a_stream_is_split():
    good = dxl.status(200, 0, b"\x01\x02")
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    for packet, why in ((bad_crc, "CRC"), (good[:-3], "length"), (b"\x00" * 12, "header")):
        with pytest.raises(dxl.PacketError, match=why):
            dxl.parse(packet)
    stream = bytearray(b"junk" + good + dxl.status(200, 0) + good[:5])
    packets = dxl.split(stream)
    assert packets == [good, dxl.status(200, 0)] and bytes(stream) == good[:5]


def test_velocity_command_and_status_block_layout():
    data = dxl.velocity_command(0.22, -1.5)
    assert struct.unpack("<6i", data) == (22, 0, 0, 0, 0, -150)
    block = bytearray(172)
    struct.pack_into("<ii", block, 136 - 10, 4096, -2048)
    struct.pack_into("<ffff", block, 96 - 10, 1.0, 0.0, 0.0, 0.0)
    values = dxl.decode_status_block(bytes(block))
    assert values["ticks"] == (4096, -2048) and values["orientation"] == (1.0, 0.0, 0.0, 0.0)


# -- LiDAR packets ------------------------------------------------------------------------
def lds01_revolution(fn_mm) -> bytes:
    """A revolution for range fn_mm(ccw_degree); raw sample n holds ranges[359 - n]."""
    out = b""
    for p in range(60):
        out += lds.lds01_packet(p, [fn_mm(359 - (6 * p + k)) for k in range(6)])
    return out


def test_lds01_revolutions_come_out_counter_clockwise_and_bad_bytes_are_counted():
    parser = lds.Lds01Parser()
    rev = lds01_revolution(lambda a: 1000 + a)
    stream = b"\x00\x13" + rev + b"\xfa\x01garbage" + rev + rev[:42]  # noise, two turns, the next begins
    revolutions = parser.feed(stream)
    assert len(revolutions) == 2
    assert revolutions[0].ranges[:3] == [1.0, 1.001, 1.002] and revolutions[0].ranges[359] == 1.359
    assert parser.counters.bad_sync > 0 and parser.counters.bad_checksum == 0
    assert revolutions[0].rpm == 300.0


def test_a_lds01_packet_that_fails_its_checksum_never_gives_ranges():
    parser = lds.Lds01Parser()
    clean = lds01_revolution(lambda a: 3000)
    # A damaged packet whose readings say 0.05 m: its revolution is dropped whole, not patched.
    damaged = bytearray(lds01_revolution(lambda a: 50))
    for p in range(60):
        if p != 7:
            damaged[42 * p : 42 * (p + 1)] = clean[42 * p : 42 * (p + 1)]
    damaged[42 * 7 + 40] ^= 0x55  # packet 7's checksum no longer matches its 0.05 m readings
    revolutions = parser.feed(clean + bytes(damaged) + clean + clean[:42])
    assert parser.counters.bad_checksum == 1 and parser.counters.bad_packets == 1
    assert len(revolutions) == 2 and all(min(r.ranges) == 3.0 for r in revolutions)
    # A damaged packet 0 (the turn's first) taints the revolution it would have started, too.
    parser = lds.Lds01Parser()
    first = bytearray(damaged)
    first[40] ^= 0x55
    revolutions = parser.feed(clean + bytes(first) + clean + clean[:42])
    assert len(revolutions) == 2 and parser.counters.bad_packets == 1
    # ignore: a firmware with another checksum still gives scans (the flag's purpose)
    lax = lds.Lds01Parser(checksum=False)
    assert len(lax.feed(clean + bytes(damaged) + clean[:42])) == 2


def test_the_lidar_diagnosis_names_the_flag_to_change():
    def counters_after(parser, data):
        before = dataclasses.replace(parser.counters)
        parser.feed(data)
        return before, parser.counters

    lds02_stream = b"".join(lds.lds02_packet(a, a + 11, [1000] * 12) for a in range(0, 360, 12))
    assert "--lidar lds02" in lds.lidar_diagnosis("lds01", *counters_after(lds.Lds01Parser(), lds02_stream))
    rev = lds01_revolution(lambda a: 1000)
    assert "--lidar lds01" in lds.lidar_diagnosis("lds02", *counters_after(lds.Lds02Parser(), rev))
    other_checksum = bytearray(rev)
    for p in range(60):
        other_checksum[42 * p + 40] ^= 0x0F
    why = lds.lidar_diagnosis("lds01", *counters_after(lds.Lds01Parser(), bytes(other_checksum) * 2))
    assert "--lidar-checksum ignore" in why
    assert lds.lidar_diagnosis("lds01", *counters_after(lds.Lds01Parser(), rev * 2 + rev[:42])) is None
    assert lds.lidar_diagnosis("lds01", *counters_after(lds.Lds01Parser(), b"")) is None  # silent: another rule


def test_lds01_revolution_with_a_missing_packet_is_dropped():
    parser = lds.Lds01Parser()
    rev = lds01_revolution(lambda a: 2000)
    without = rev[: 10 * 42] + rev[11 * 42 :]
    assert parser.feed(rev + without + rev + rev[:42]) and parser.counters.bad_packets == 1


def test_lds02_packets_crc_and_angles():
    parser = lds.Lds02Parser()
    stream = b""
    for _ in range(2):
        for start in range(0, 360, 12):  # clockwise raw angles; 12 points of 1 degree each
            stream += lds.lds02_packet(start, start + 11, [1000 + ((360 - (start + k)) % 360) for k in range(12)])
    stream += lds.lds02_packet(0, 11, [500] * 12)
    bad = bytearray(lds.lds02_packet(0, 11, [1] * 12))
    bad[10] ^= 1
    revs = parser.feed(b"\x54\x00" + bytes(bad) + stream)
    assert len(revs) >= 1
    assert revs[-1].ranges[1] == pytest.approx(1.001) and revs[-1].ranges[90] == pytest.approx(1.090)
    assert parser.counters.bad_checksum >= 1


# -- odometry and safety ----------------------------------------------------------------
def test_odometry_from_ticks_as_turtlebot3_node():
    odom = WheelOdometry(BURGER_WHEELS, use_imu=False)
    odom.update((0, 0), 0.0)
    per_metre = 4096 / (2 * math.pi * 0.033)
    odom.update((round(per_metre), round(per_metre)), 1.0)  # both wheels 1 m
    assert (odom.x, odom.y, odom.yaw) == pytest.approx((1.0, 0.0, 0.0), abs=1e-3)
    assert odom.v == pytest.approx(1.0, abs=1e-3)
    quarter = math.pi / 2 * 0.160 / 2 * per_metre  # turn in place by +90 degrees
    odom.update((round(per_metre - quarter), round(per_metre + quarter)), 2.0)
    assert odom.yaw == pytest.approx(math.pi / 2, abs=1e-3) and odom.x == pytest.approx(1.0, abs=1e-3)
    imu = WheelOdometry(BURGER_WHEELS)
    imu.update((0, 0), 0.0, imu=0.3)
    imu.update((100, 100), 0.1, imu=0.5)  # the IMU's yaw change wins over the wheels'
    assert imu.yaw == pytest.approx(0.2)
    assert imu_yaw(math.cos(0.4), 0, 0, math.sin(0.4)) == pytest.approx(0.8)


def test_emergency_stop_watches_the_direction_of_travel_only():
    cfg = SafetyConfig(stop_distance=0.3)
    ranges = [3.0] * 360
    ranges[0] = 0.2  # straight ahead
    assert blocked(ranges, 0.0, math.radians(1), 0.1, 0.0, cfg)
    assert not blocked(ranges, 0.0, math.radians(1), 0.0, 1.0, cfg)  # turning in place
    side = [3.0] * 360
    side[90] = 0.2  # to the left
    assert not blocked(side, 0.0, math.radians(1), 0.1, 0.0, cfg)
    d = Deadman(0.5)
    assert d.stale(0.0)
    d.feed(1.0)
    assert not d.stale(1.4) and d.stale(1.6)


def test_the_bridges_status_line_is_never_empty():
    """With every counter at zero it says so, instead of printing "fgrl-bridge: " alone."""
    from types import SimpleNamespace

    from fgrl_deploy.bridge import status_line

    idle = SimpleNamespace(counters={"commands": 0}, transport=SimpleNamespace(counters={"scans": 0}))
    assert status_line(idle, lc=None) == "fgrl-bridge: nothing yet (no command, scan or refusal since start)"
    busy = SimpleNamespace(counters={"commands": 3}, transport=SimpleNamespace(counters={"scans": 5}))
    assert status_line(busy, lc=None) == "fgrl-bridge: commands 3, scans 5"


def test_the_trial_layout_prints_as_a_table_to_tape_out_and_as_json(capsys):
    from fgrl_deploy.field_trial import main
    from fgrl_deploy.trial_layout import LAYOUTS

    assert main(["--print-layout"]) == 0  # the default: the paper's
    table = capsys.readouterr().out
    assert "layout paper: a walled area 6 m x 6 m" in table
    assert "tb3_0          1.00         3.00              0        5.00        5.00               4.47" in table
    assert [line.split()[1] for line in table.splitlines()[-4:]] == ["disc", "box", "box", "triangle"]
    assert "(2.28, 2.19) (2.10, 1.89) (2.46, 1.89)" in table  # the wedge's corners, to mark on the floor
    assert main(["--print-layout", "--json", "--robots", "a", "b"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == LAYOUTS["paper"].to_json()
    assert printed["robots"][1] == {"start": [5.0, 3.0, 180.0], "goal": [1.0, 1.0]}
    assert [o["shape"] for o in printed["obstacles"]] == ["disc", "box", "box", "triangle"]
    assert main(["--print-layout", "--layout", "wide"]) == 0  # the trial's earlier layout, by name
    wide = capsys.readouterr().out
    assert "a walled area 10 m x 10 m" in wide and wide.count("disc") == 4
    assert main(["--trials", "1"]) == 2  # no --out: nowhere to record a trial


def test_the_trial_reports_both_clocks_and_derives_its_time_limit_from_the_policys():
    from fgrl.task.config import TaskConfig
    from fgrl_deploy.field_trial import clocks, default_max_seconds

    k = time_scale(PAPER, BURGER)
    assert k == pytest.approx(0.22)
    # In the simulator the run's seconds are the policy's; on a Burger the same path takes 1/k as long.
    assert clocks({"robot_time_s": 9.47}, sim=True, k=k) == {"time_to_goal_policy_s": 9.47,
                                                             "time_to_goal_robot_s": 43.045}  # fmt: skip
    # On robots the wall clock is the robot's; the policy's is k times it.
    assert clocks({"wall_s": 43.045}, sim=False, k=k) == {"time_to_goal_robot_s": 43.045,
                                                          "time_to_goal_policy_s": 9.47}  # fmt: skip
    assert default_max_seconds(TaskConfig(), k) == pytest.approx(1000 / 30 / 0.22, abs=0.05)  # 151.5 s


def test_unattended_trials_still_wait_for_the_robots_to_be_put_back():
    from fgrl_deploy.field_trial import confirmed, wait_for_reset

    said, slept = [], []
    wait_for_reset(2, 20, 12.0, say=said.append, sleep=slept.append)
    assert sum(slept) == 12.0 and "they move in 12 s" in said[0] and said[1:] == ["  7 s", "  2 s"]
    record = {"robots": {"tb3_0": {"outcome": "success", "final_distance": 0.46},
                         "tb3_1": {"outcome": "error"}}}  # fmt: skip
    answers = iter(["maybe", "N"])
    confirmed(record, ask=lambda question: next(answers))
    assert record["robots"]["tb3_0"]["confirmed_at_goal"] is False  # asked again until y or n
    assert "confirmed_at_goal" not in record["robots"]["tb3_1"]  # a drive that failed has nothing to judge


def test_the_trial_and_the_drive_refuse_a_key_they_cannot_use_and_a_lan_without_one(tmp_path):
    """Before anything starts: a key file that cannot be read (a relative path from another
    directory, say) is refused with its reason, and so is a URL that leaves the host with no key."""
    import os
    import subprocess
    import sys

    def run(module, *args, **env):
        return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=60,
                              env={**os.environ, **env}, cwd=tmp_path, stdin=subprocess.DEVNULL)  # fmt: skip

    trial = run("fgrl_deploy.field_trial", "--sim", "--out", "t", FGRL_AUTH_KEY_FILE="run.key")
    assert trial.returncode == 2 and "FGRL_AUTH_KEY_FILE: cannot read the key file run.key" in trial.stderr
    assert "Traceback" not in trial.stderr
    lan = run("fgrl_deploy.field_trial", "--out", "t", "--lcm-url", "udpm://239.255.76.67:7667?ttl=1")
    assert lan.returncode == 2 and "--no-auth for an isolated network" in lan.stderr
    drive = run("fgrl_deploy.drive", "--robot", "r", "--goal", "1", "0", FGRL_AUTH_KEY_FILE="run.key")
    assert drive.returncode == 2 and "cannot read the key file" in drive.stderr and "Traceback" not in drive.stderr
    (tmp_path / "run.key").write_bytes(b"x" * 32)  # a usable key: the trial goes on (here: no one to press Enter)
    waits = run("fgrl_deploy.field_trial", "--out", "t", "--trials", "1", "--lcm-url", "udpm://239.255.76.67:7667?ttl=0",
                FGRL_AUTH_KEY_FILE="run.key")  # fmt: skip
    assert waits.returncode == 130 and "give --yes" in waits.stderr and "Traceback" not in waits.stderr


def test_the_bridge_runs_without_cyclonedds_until_the_ros2_transport_is_asked_for():
    """cyclonedds is the ROS 2 transport's alone: --help and the serial transport need no DDS
    (a Pi whose Python has no cyclonedds wheel); --transport ros2 without it says what to install."""
    import subprocess
    import sys

    without = ("import runpy, sys; sys.modules['cyclonedds'] = None; sys.argv = ['fgrl-bridge', *sys.argv[1:]]; "
               "runpy.run_module('fgrl_deploy.bridge', run_name='__main__')")  # fmt: skip
    shown = subprocess.run([sys.executable, "-c", without, "--help"], capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0 and "--transport" in shown.stdout
    serial = subprocess.run([sys.executable, "-c", without, "--robot", "tb3_0", "--transport", "serial",
                             "--lidar-port", "/nonexistent/lidar", "--opencr-port", "/nonexistent/opencr"],
                            capture_output=True, text=True, timeout=60)  # fmt: skip
    assert serial.returncode == 2 and "cyclonedds" not in serial.stderr  # got as far as the ports
    ros2 = subprocess.run([sys.executable, "-c", without, "--robot", "tb3_0", "--transport", "ros2"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert ros2.returncode == 2 and "needs cyclonedds" in ros2.stderr and "Traceback" not in ros2.stderr
