"""fgrl-launch --engine flower: a run's rounds over Flower's deployment engine (a SuperLink, and a
SuperNode and a simulator per site, on loopback inside the test's network namespace)."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys

from fgrl.paths import REPO_ROOT

_spec = importlib.util.spec_from_file_location("run_fingerprint", REPO_ROOT / "scripts" / "run-fingerprint.py")
fingerprint = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fingerprint)

RUN = ["--algo", "fgrl", "--agents", "2", "--envs", "env1,env2", "--rounds", "3", "--episodes-per-round", "2"]
RUN += ["--max-steps", "150", "--seed", "0", "--warmup-steps", "100", "--batch-size", "32", "--eval-episodes", "1"]


def _launch(lcm_bus, run_dir, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus,
                           *RUN, *args], capture_output=True, text=True, timeout=900)  # fmt: skip


def _fingerprint(run_dir) -> dict[str, str]:
    out = {}
    for agent in ("agent0", "agent1"):
        out[f"{agent}/episodes.csv"] = fingerprint.table_hash(run_dir / agent / "episodes.csv")
        out[f"{agent}/policy.pt"] = fingerprint.actor_hash(run_dir / agent / "policy.pt")
    out["rounds.csv"] = fingerprint.table_hash(run_dir / "aggregator" / "rounds.csv")
    out["global-policy.pt"] = fingerprint.actor_hash(run_dir / "aggregator" / "global-policy.pt")
    return out


def test_a_run_over_flower_writes_the_run_directory_and_equals_the_run_over_lcm(lcm_bus, tmp_path):
    over_flower = _launch(lcm_bus, tmp_path / "flower", "--engine", "flower")
    assert over_flower.returncode == 0, over_flower.stdout[-2000:] + over_flower.stderr[-3000:]
    run = tmp_path / "flower"
    assert json.loads((run / "config.json").read_text())["engine"] == "flower"
    rounds = list(csv.DictReader((run / "aggregator" / "rounds.csv").open()))
    assert [(r["round"], r["agent"], r["arrived"]) for r in rounds] == [
        (str(m), a, "1") for m in (1, 2, 3) for a in ("agent0", "agent1")
    ]
    summary = json.loads((run / "summary.json").read_text())
    assert all(summary["per_agent"][a]["episodes"] == 6 for a in ("agent0", "agent1"))
    assert all(summary["per_agent"][a]["evaluation"]["episodes"] == 1 for a in ("agent0", "agent1"))
    for part in ("training.png", "aggregator/global-policy.pt", "aggregator/global.safetensors"):
        assert (run / part).exists(), part
    assert list((run / "aggregator").glob("events.out.tfevents.*")) and list((run / "agent0").glob("events.out.*"))
    over_lcm = _launch(lcm_bus, tmp_path / "lcm")
    assert over_lcm.returncode == 0, over_lcm.stderr[-3000:]
    # The same seeds, the same strategy: every episode, round and model the same, to the bit.
    assert _fingerprint(run) == _fingerprint(tmp_path / "lcm")


def _descendants(pid: int) -> list[int]:
    """pid and every process below it (a site's SuperNode and the ClientApps it started)."""
    from fgrl.process import children

    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children(p, zombies=True)
    return out


def test_a_site_that_dies_mid_round_is_missing_from_that_round_and_the_run_finishes(lcm_bus, tmp_path):
    import os
    import signal
    import time

    from fgrl.process import Child

    run = tmp_path / "run"
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run), "--lcm-url", lcm_bus, "--engine", "flower"]
    argv += ["--algo", "fgrl", "--agents", "2", "--envs", "env1", "--rounds", "3", "--episodes-per-round", "3"]
    # A deadline four times a round (not a race on a loaded machine): the dead site's round waits it out.
    argv += ["--max-steps", "100", "--round-timeout", "60", "--eval-episodes", "0", "--restart-delay", "1"]
    launch = Child(argv, stdout=(tmp_path / "out").open("w"), stderr=subprocess.STDOUT)
    try:
        rounds_csv, killed = run / "aggregator" / "rounds.csv", False
        deadline = time.monotonic() + 300
        while launch.alive() and time.monotonic() < deadline:
            rows = list(csv.DictReader(rounds_csv.open())) if rounds_csv.exists() else []
            if not killed and rows:  # round 1 closed: site 1 dies in round 2 (its SuperNode and ClientApp)
                episodes = run / "agent1" / "episodes.csv"
                while len(episodes.read_text().splitlines()) < 1 + 3 + 1 and time.monotonic() < deadline:
                    time.sleep(0.1)  # one episode of round 2 done
                pid = json.loads((run / "processes.json").read_text())["supernode1"]
                for p in _descendants(pid):
                    try:
                        os.kill(p, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                killed = True
            time.sleep(0.2)
        assert launch.popen.wait(60) == 0, (tmp_path / "out").read_text()[-3000:]
    finally:
        launch.stop()
    assert killed
    rows = list(csv.DictReader(rounds_csv.open()))
    by = {(r["round"], r["agent"]): r for r in rows}
    assert sorted(by) == [(str(m), a) for m in (1, 2, 3) for a in ("agent0", "agent1")]  # every round closed
    assert by[("2", "agent1")]["arrived"] == "0" and by[("2", "agent0")]["arrived"] == "1"  # closed with the rest
    assert by[("3", "agent1")]["arrived"] == "1"  # the site came back (restarted) and joined the next round
    assert "supernode1" in (run / "launch.log").read_text()  # the restart is on record


def test_a_run_over_flower_cut_by_a_power_loss_resumes_and_repeats_nothing(lcm_bus, tmp_path):
    """Every process of the run killed at once mid-run; `--resume` goes on from the aggregation's
    checkpoint and the agents' (each round and agent logged once) and ends as the uncut run would."""
    import os
    import signal
    import time

    cut, whole = tmp_path / "cut", tmp_path / "whole"
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(cut), "--lcm-url", lcm_bus, "--engine", "flower",
            *RUN]  # fmt: skip
    first = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        rounds_csv, deadline = cut / "aggregator" / "rounds.csv", time.monotonic() + 300
        while not (rounds_csv.exists() and len(rounds_csv.read_text().splitlines()) >= 3) and first.poll() is None:
            assert time.monotonic() < deadline, "round 1 never closed"
            time.sleep(0.2)
        time.sleep(3.0)  # into round 2
    finally:
        # Every process of the run, by the tree below the launcher: Flower's SuperExec starts its apps in
        # a session of their own, out of reach of the launcher's process group (a ServerApp left that
        # way hung on for an hour after CI). Found first, then killed at once, as a power cut would.
        for p in _descendants(first.pid):
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        first.wait(30)
    done = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    rows = list(csv.DictReader((cut / "aggregator" / "rounds.csv").open()))
    assert sorted((r["round"], r["agent"]) for r in rows) == [
        (str(m), a) for m in (1, 2, 3) for a in ("agent0", "agent1")
    ]
    assert all(r["arrived"] == "1" for r in rows)
    uncut = _launch(lcm_bus, whole, "--engine", "flower")
    assert uncut.returncode == 0, uncut.stderr[-3000:]
    assert _fingerprint(cut) == _fingerprint(whole)  # nothing repeated, nothing lost: the same run
