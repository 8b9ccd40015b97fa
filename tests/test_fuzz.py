"""Hostile input on every channel of a running federated training: nothing crashes or hangs.

Random bytes, truncated and bit-flipped valid messages, forged counts, NaN and infinite
values, on every channel of the run, while fgrl-launch trains two agents for two rounds.
The run must finish with every round, and the simulator must have counted what it dropped.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import threading
import time
from collections import Counter

import lcm
import numpy as np

from fgrl.transport import msgs


def _valid_messages(rng):
    scan = msgs.laser_scan_t()
    scan.robot, scan.seq, scan.num_ranges = "agent0", int(rng.integers(0, 1000)), 24
    scan.ranges = [float("nan")] * 12 + [float("inf")] * 12
    odom = msgs.odometry_t()
    odom.robot, odom.seq, odom.x, odom.y, odom.yaw = "agent0", int(rng.integers(0, 1000)), float("nan"), 1e308, math.inf
    cmd = msgs.velocity_command_t()
    cmd.robot, cmd.answers_seq, cmd.v, cmd.w = "agent1", int(rng.integers(0, 1000)), float("nan"), float("inf")
    reset = msgs.episode_reset_t()
    reset.episode_id, reset.arena_max_x, reset.arena_max_y = int(rng.integers(1, 10**9)), float("nan"), 10.0
    chunk = msgs.model_chunk_t()
    chunk.sender, chunk.transfer_id, chunk.round, chunk.kind = "agent0", int(rng.integers(0, 10**6)), 1, 1
    chunk.zeta, chunk.phi, chunk.total_bytes, chunk.num_chunks = float("nan"), -1.0, 10**12, 2**30
    chunk.data, chunk.num_bytes = rng.bytes(64), 64
    request = msgs.transfer_request_t()
    request.requester, request.sender, request.kind = "aggregator", "agent1", 1
    request.missing, request.num_missing = [2**31 - 1, -5], 2
    status = msgs.sim_status_t()
    status.kind, status.robots, status.num_robots = 1, ["agent0"], 1
    return {
        "fgrl/agent0/SCAN": scan.encode(), "fgrl/agent0/ODOM": odom.encode(), "fgrl/agent1/CMD": cmd.encode(),
        "fgrl/SIM/RESET": reset.encode(), "fgrl/FL/LOCAL": chunk.encode(), "fgrl/FL/GLOBAL": chunk.encode(),
        "fgrl/FL/REQUEST": request.encode(), "fgrl/SIM/STATUS": status.encode(),
    }  # fmt: skip


class Fuzzer(threading.Thread):
    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.lc, self.stop, self.sent = lcm.LCM(url), False, Counter()

    def run(self) -> None:
        rng = np.random.default_rng(0)
        while not self.stop:
            for channel, data in _valid_messages(rng).items():
                variants = [
                    rng.bytes(int(rng.integers(0, 300))),  # garbage
                    data[: int(rng.integers(0, len(data)))],  # truncated
                    bytes(b ^ (1 << int(rng.integers(8))) if rng.random() < 0.05 else b for b in data),  # bit flips
                    data,  # well-formed, hostile values
                ]
                for v in variants:
                    self.lc.publish(channel, v)
                    self.sent[channel] += 1
            time.sleep(0.002)


def test_a_federated_run_survives_garbage_on_every_channel(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    fuzzer = Fuzzer(lcm_bus)
    statuses = []
    listener = lcm.LCM(lcm_bus)
    listener.subscribe("fgrl/SIM/STATUS", lambda c, d: statuses.append(d)).set_queue_capacity(100_000)
    listening = threading.Event()

    def listen():
        while not listening.is_set():
            listener.handle_timeout(50)

    ear = threading.Thread(target=listen, daemon=True)
    ear.start()
    fuzzer.start()
    try:
        done = subprocess.run(
            [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, "--algo", "fgrl",
             "--agents", "2", "--envs", "env1,env2", "--rounds", "2", "--episodes-per-round", "2",
             "--max-steps", "60", "--round-timeout", "60"],
            capture_output=True, text=True, timeout=600,
        )  # fmt: skip
    finally:
        fuzzer.stop = True
        fuzzer.join()
        listening.set()
        ear.join()
    assert done.returncode == 0, done.stderr[-3000:]
    rounds = list(csv.DictReader((run_dir / "aggregator" / "rounds.csv").open()))
    assert [(r["round"], r["agent"], r["arrived"]) for r in rounds] == [
        ("1", "agent0", "1"), ("1", "agent1", "1"), ("2", "agent0", "1"), ("2", "agent1", "1"),
    ]  # fmt: skip
    for k in range(2):
        rows = list(csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open()))
        assert len(rows) == 4 and all(math.isfinite(float(r["return"])) for r in rows)
    assert len(fuzzer.sent) == 8 and min(fuzzer.sent.values()) >= 1000, fuzzer.sent  # thousands per channel
    heartbeat = None
    for data in statuses:
        try:
            m = msgs.sim_status_t.decode(data)
        except Exception:
            continue  # the fuzzer's own forged status messages
        if m.kind == msgs.sim_status_t.HEARTBEAT and m.clock:
            heartbeat = m
    assert heartbeat is not None  # the simulator kept reporting through the flood
    assert heartbeat.decode_errors > 0 and heartbeat.rejected_resets + heartbeat.rejected_commands > 0
