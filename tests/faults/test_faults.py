"""Fault injection: short federated trainings with a process killed, packets lost, a disk full.

Each test runs fgrl-launch on a private bus (the lcm_bus fixture) and breaks one thing
on purpose, then checks that the run finishes with every round, nothing counted twice,
nothing lost. `pytest tests/faults` runs them on their own. The waits below are for
conditions (a file holding a row, a message on the bus), with generous deadlines; the
only durations that matter are the restart delay and the round deadline, which are
chosen ten seconds or more apart.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

SHORT_RUN = ["--agents", "2", "--envs", "env1,env2", "--episodes-per-round", "2", "--max-steps", "60"]


def launcher(lcm_bus: str, run_dir: Path, *args: str, env: dict | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, *args]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def finish(proc: subprocess.Popen, timeout: float = 300) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"fgrl-launch did not finish in {timeout} s:\n{err[-3000:]}")
    return proc.returncode, out, err


def wait_for(condition, what: str, timeout: float = 120, run_dir: Path | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}" + (run_state(run_dir) if run_dir else ""))


def run_state(run_dir: Path) -> str:
    """The tails of a run's round table and logs, for a failure's message."""
    parts = []
    for name in ("aggregator/rounds.csv", "launch.log", "agent0/agent.log", "agent1/agent.log", "agent1/episodes.csv"):
        path = run_dir / name
        text = path.read_text(errors="replace") if path.exists() else "(none)"
        parts.append(f"--- {name} (last 40 lines)\n" + "\n".join(text.splitlines()[-40:]))
    return "\n" + "\n".join(parts)


def rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def completed(run_dir: Path, agent: str) -> list[dict]:
    return [r for r in rows(run_dir / agent / "episodes.csv") if r["outcome"] != "aborted"]


def pid_of(run_dir: Path, name: str) -> int:
    wait_for(lambda: name in json.loads((run_dir / "processes.json").read_text() or "{}")
             if (run_dir / "processes.json").exists() else False, f"{name}'s pid")  # fmt: skip
    return json.loads((run_dir / "processes.json").read_text())[name]


def check_every_round_once(run_dir: Path, rounds: int, agents=("agent0", "agent1")) -> list[dict]:
    table = rows(run_dir / "aggregator" / "rounds.csv")
    expected = [(m, a) for m in range(1, rounds + 1) for a in agents]
    assert sorted((int(r["round"]), r["agent"]) for r in table) == expected
    for a in agents:  # every episode played and logged once, aborted ones aside
        assert [int(r["episode"]) for r in completed(run_dir, a)] == list(range(2 * rounds))
    return table


def test_a_killed_agent_is_left_out_of_its_round_restarted_and_rejoins(lcm_bus, tmp_path):
    """The run is planned far longer than it is let run, and stopped once agent1 is back in a
    round: on a loaded machine a fixed five rounds ended before the restarted agent1 could
    rejoin, so the test waits for conditions, never for a number of rounds."""
    run_dir = tmp_path / "run"
    # The restart comes 20 s after the kill, past the 12 s round deadline: the round must close without it.
    proc = launcher(lcm_bus, run_dir, *SHORT_RUN, "--rounds", "1000", "--round-timeout", "12", "--restart-delay", "20")
    table_path = run_dir / "aggregator" / "rounds.csv"
    killed_after = 0  # the last round closed when agent1 was killed

    def left_out() -> int | None:
        """The first round after the kill that closed with agent0's model and without agent1's (on a
        loaded machine the first rounds may close without either: slow starts are not the kill)."""
        table = rows(table_path)
        arrived = {(int(r["round"]), r["agent"]) for r in table if r["arrived"] == "1"}
        closed = sorted({int(r["round"]) for r in table})
        return next((m for m in closed if m > killed_after and (m, "agent0") in arrived
                     and (m, "agent1") not in arrived), None)  # fmt: skip

    def rejoined() -> bool:
        m = left_out()
        return m is not None and any(
            r["agent"] == "agent1" and r["arrived"] == "1" and int(r["round"]) > m for r in rows(table_path)
        )

    try:
        agent1 = pid_of(run_dir, "agent1")
        wait_for(lambda: len(completed(run_dir, "agent1")) >= 3, "agent1 in the middle of round 2")
        killed_after = max((int(r["round"]) for r in rows(table_path)), default=0)
        os.kill(agent1, signal.SIGKILL)
        wait_for(rejoined, "a round closed without agent1, then agent1 back in a later one", 600, run_dir)
        proc.send_signal(signal.SIGTERM)
        code, _, err = finish(proc)
    finally:  # a failure must not leave a 1,000-round run behind
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 130, err[-3000:]  # stopped on request, resumable
    table = rows(table_path)
    rounds = max(int(r["round"]) for r in table)
    assert sorted((int(r["round"]), r["agent"]) for r in table) == [
        (m, a) for m in range(1, rounds + 1) for a in ("agent0", "agent1")
    ]
    for a in ("agent0", "agent1"):  # every episode logged once, in order, aborted ones aside
        episodes = [int(r["episode"]) for r in completed(run_dir, a)]
        assert episodes == list(range(len(episodes)))
    events = (run_dir / "launch.log").read_text()
    assert "agent1 was killed by SIGKILL" in events and "agent1 restarted" in events
    # It caught up with the global model of the round it missed before going on.
    assert "caught up with the global model" in (run_dir / "agent1" / "agent.log").read_text()


def test_a_killed_simulator_aborts_the_episodes_in_flight_and_the_run_goes_on(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    proc = launcher(lcm_bus, run_dir, *SHORT_RUN, "--rounds", "3", "--round-timeout", "120", "--restart-delay", "1")
    sim = pid_of(run_dir, "sim")
    wait_for(lambda: len(completed(run_dir, "agent0")) >= 1, "agent0's first episode")
    os.kill(sim, signal.SIGKILL)  # agent0 is past its first episode (a short one may be done, too)
    code, _, err = finish(proc)
    assert code == 0, err[-3000:]
    table = check_every_round_once(run_dir, 3)
    assert all(r["arrived"] == "1" for r in table)
    events = (run_dir / "launch.log").read_text()
    assert "sim was killed by SIGKILL" in events and "sim restarted" in events
    aborted = [r for r in rows(run_dir / "agent0" / "episodes.csv") if r["outcome"] == "aborted"]
    assert aborted and int(aborted[0]["episode"]) >= 1
    # played again: the episode in flight is among the completed ones, which have no gap (above)
    assert aborted[0]["episode"] in {r["episode"] for r in completed(run_dir, "agent0")}
    # zeta counts the completed episodes of the round only
    episodes = completed(run_dir, "agent0")[:2]
    zeta = sum(r["outcome"] == "success" for r in episodes) / 2
    assert float(next(r for r in table if r["round"] == "1" and r["agent"] == "agent0")["zeta"]) == zeta


def test_a_killed_aggregator_restarts_from_its_checkpoint_and_gets_the_models_again(lcm_bus, tmp_path):
    import lcm

    from fgrl.transport import msgs

    run_dir = tmp_path / "run"
    proc = launcher(lcm_bus, run_dir, *SHORT_RUN, "--rounds", "3", "--round-timeout", "90", "--restart-delay", "1")
    aggregator = pid_of(run_dir, "aggregator")
    wait_for(lambda: any(r["round"] == "1" for r in rows(run_dir / "aggregator" / "rounds.csv")), "round 1")
    # Kill it the moment it confirms the first local model of round 2: that agent now waits
    # for a global model the dead aggregator will never send.
    bus, confirmed = lcm.LCM(lcm_bus), []

    def on_request(_channel, data):
        r = msgs.transfer_request_t.decode(data)
        if r.requester == "aggregator" and r.kind == msgs.transfer_request_t.COMPLETE:
            confirmed.append(r.sender)

    bus.subscribe("fgrl/FL/REQUEST", on_request)
    deadline = time.monotonic() + 120
    while not confirmed and time.monotonic() < deadline:
        bus.handle_timeout(50)
    assert confirmed, "no local model of round 2 was confirmed"
    os.kill(aggregator, signal.SIGKILL)
    code, _, err = finish(proc)
    assert code == 0, err[-3000:]
    table = check_every_round_once(run_dir, 3)
    assert all(r["arrived"] == "1" for r in table), [r for r in table if r["arrived"] != "1"]
    events = (run_dir / "launch.log").read_text()
    assert "aggregator was killed by SIGKILL" in events and "aggregator restarted" in events
    assert (run_dir / "aggregator" / "global-policy.pt").exists()


def test_five_percent_of_messages_lost_and_some_late_the_run_still_has_every_round(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    env = dict(os.environ, FGRL_FAULTS="drop=0.05,delay=0.05,delay_s=0.02,seed=1")
    proc = launcher(lcm_bus, run_dir, *SHORT_RUN, "--rounds", "3", "--round-timeout", "120", env=env)
    code, _, err = finish(proc, timeout=400)
    assert code == 0, err[-3000:]
    table = check_every_round_once(run_dir, 3)
    assert all(r["arrived"] == "1" for r in table)
    # The faults were real: every process reports what it dropped.
    dropped = received = 0
    for log in [run_dir / a / f"{a}.log" if a == "aggregator" else run_dir / a / "agent.log"
                for a in ("agent0", "agent1", "aggregator")]:  # fmt: skip
        for line in log.read_text().splitlines():
            if line.startswith("FGRL_FAULTS:"):
                words = line.split()
                dropped, received = dropped + int(words[4]), received + int(words[6])
    assert received > 1000 and 0.03 < dropped / received < 0.07, (dropped, received)


def test_a_full_disk_stops_the_run_with_a_clear_error_and_the_last_checkpoint_intact(lcm_bus, tmp_path):
    # A 4 MiB tmpfs in a private mount namespace: the replay buffer's first claim (1 MB) and
    # the first checkpoint (1.8 MB before any update) fit, its successor (written beside it
    # before the rename) does not.
    script = tmp_path / "full.sh"
    script.write_text(f"""set -u
mkdir -p {tmp_path}/disk && mount -t tmpfs -o size=4m tmpfs {tmp_path}/disk
{sys.executable} -m fgrl.run.launch --algo td3 --agents 1 --rounds 1 --episodes-per-round 4 --max-steps 40 \\
  --lcm-url '{lcm_bus}' --run-dir {tmp_path}/disk/run > {tmp_path}/launch.out 2> {tmp_path}/launch.err
echo "launch exit $?"
cp {tmp_path}/disk/run/agent0/agent.log {tmp_path}/agent.log
{sys.executable} -c "
import torch
state = torch.load('{tmp_path}/disk/run/agent0/checkpoint.pt', weights_only=False)
print('checkpoint episode', state['episode'])
"
ls -a {tmp_path}/disk/run/agent0
""")
    done = subprocess.run(["unshare", "-m", "sh", str(script)], capture_output=True, text=True, timeout=300)
    assert "launch exit 1" in done.stdout, done.stdout + done.stderr
    agent_log = (tmp_path / "agent.log").read_text()
    assert "No space left on device" in agent_log and "the previous file is intact" in agent_log
    assert "agent0 exited with status 4 (a checkpoint could not be written)" in (tmp_path / "launch.err").read_text()
    assert "checkpoint episode 1" in done.stdout  # the last good one loads
    assert ".checkpoint.pt." not in done.stdout  # no temporary file left behind
    assert "restart" not in (tmp_path / "launch.err").read_text()  # a full disk is not cured by restarting


@pytest.mark.slow
def test_checkpoint_writes_fail_cleanly_on_a_read_only_or_full_directory(tmp_path):
    script = tmp_path / "ro.sh"
    script.write_text(f"""set -e
mkdir -p {tmp_path}/d && mount -t tmpfs -o size=3m tmpfs {tmp_path}/d
{sys.executable} - <<'EOF'
import os, torch
from pathlib import Path
from fgrl.files import CheckpointError, atomic_torch_save
from fgrl.rl.replay import ReplayBuffer
import numpy as np
path = Path("{tmp_path}/d/ck.pt")
atomic_torch_save({{"a": torch.ones(10)}}, path)
try:
    atomic_torch_save({{"a": torch.zeros(1_000_000)}}, path)  # 4 MB on a 3 MB disk
except CheckpointError as e:
    print("full:", e)
buffer = ReplayBuffer(1_000_000, 28, 2, directory=Path("{tmp_path}/d/replay"))
try:
    for i in range(1_000_000):
        buffer.add(np.zeros(28), np.zeros(2), 0.0, np.zeros(28), 1.0)
except CheckpointError as e:
    print("replay:", e)
del buffer  # its maps are open for writing: the remount would be refused as busy
assert os.system("mount -o remount,ro {tmp_path}/d") == 0
try:
    atomic_torch_save({{"a": torch.zeros(10)}}, path)
except CheckpointError as e:
    print("read-only:", e)
print("kept", float(torch.load(path)["a"].sum()), sorted(os.listdir("{tmp_path}/d")))
EOF
""")
    done = subprocess.run(["unshare", "-m", "sh", str(script)], capture_output=True, text=True, timeout=120)
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    assert "full: cannot write" in out and "No space left on device" in out
    assert "replay: cannot extend the replay buffer" in out  # an error, not a SIGBUS
    assert "read-only: cannot write" in out and "Read-only file system" in out
    assert "kept 10.0 ['ck.pt', 'replay']" in out


def _power_cut(proc: subprocess.Popen, run_dir: Path, moment, what: str) -> None:
    """SIGKILL to every process of the run at once (the launcher leads their process group) as
    soon as moment() holds, as a power cut or the OOM killer of a process group would."""
    deadline = time.monotonic() + 300
    while not moment():
        assert proc.poll() is None and time.monotonic() < deadline, f"the run ended before {what}" + run_state(run_dir)
        time.sleep(0.002)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    wait_for(lambda: _group_gone(proc.pid), "every process of the run to be gone")


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def _writing(run_dir: Path, name: str) -> bool:
    return any(run_dir.rglob(f".{name}.tmp-*"))


def test_a_power_cut_at_any_moment_loses_nothing_and_repeats_nothing(lcm_bus, tmp_path):
    """Every process of a run killed at once, four times: mid-episode, while an agent writes its
    checkpoint, while the aggregator writes the round's global model, and between rounds; each
    time `--resume` alone goes on. The run ends with every episode and every (round, agent)
    exactly once, summary.json agreeing with them, its record unchanged, no temporary file left."""
    run_dir, rounds = tmp_path / "run", 5
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, *SHORT_RUN,
            "--rounds", str(rounds)]  # fmt: skip

    def start(*args: str) -> subprocess.Popen:
        return subprocess.Popen([*args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)  # fmt: skip

    def episodes(agent: str) -> int:
        return len(rows(run_dir / agent / "episodes.csv"))

    def rounds_logged() -> int:
        return len(rows(run_dir / "aggregator" / "rounds.csv"))

    resume = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--resume"]
    _power_cut(start(*argv), run_dir, lambda: episodes("agent0") >= 1, "an episode")
    record = (run_dir / "config.json").read_bytes()
    _power_cut(start(*resume), run_dir, lambda: _writing(run_dir, "checkpoint.pt"), "a checkpoint's write")
    _power_cut(start(*resume), run_dir, lambda: _writing(run_dir, "global.safetensors"), "a global model's write")
    logged = rounds_logged()
    _power_cut(start(*resume), run_dir, lambda: rounds_logged() > logged, "a round's end")
    done = start(*resume)
    code, _, err = finish(done)
    assert code == 0, err + run_state(run_dir)
    check_every_round_once(run_dir, rounds)
    summary = json.loads((run_dir / "summary.json").read_text())
    for agent in ("agent0", "agent1"):
        assert summary["per_agent"][agent]["episodes"] == len(completed(run_dir, agent)) == 2 * rounds
    assert (run_dir / "config.json").read_bytes() == record
    assert list(run_dir.rglob("*.tmp-*")) == []


def test_a_td3_run_cut_and_resumed_is_the_uninterrupted_run(lcm_bus, tmp_path):
    """Lockstep makes a trajectory reproducible and the checkpoint holds the replay buffer and every
    random state: a run killed at once mid-training and resumed ends with the same episodes and
    the same policy, bit for bit, as the same run left alone."""
    argv = ["--algo", "td3", "--agents", "1", "--envs", "env2", "--seed", "5", "--rounds", "1",
            "--episodes-per-round", "5", "--max-steps", "200", "--warmup-steps", "300"]  # fmt: skip
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    code, _, err = finish(launcher(lcm_bus, whole, *argv))
    assert code == 0, err
    proc = subprocess.Popen([sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(cut), "--lcm-url", lcm_bus,
                             *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    _power_cut(proc, cut, lambda: len(rows(cut / "agent0" / "episodes.csv")) >= 3, "the third episode")
    code, _, err = finish(launcher(lcm_bus, cut, "--resume"))
    assert code == 0, err

    def played(run: Path) -> list[tuple]:
        return [(r["episode"], r["outcome"], r["steps"], r["return"], r["total_steps"], r["updates"])
                for r in rows(run / "agent0" / "episodes.csv")]  # fmt: skip

    assert played(cut) == played(whole)
    a, b = (torch.load(run / "agent0" / "policy.pt", weights_only=True)["actor"] for run in (whole, cut))
    assert all(torch.equal(a[k], b[k]) for k in a)
