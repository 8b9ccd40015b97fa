"""fgrl-experiment paper end to end at a toy scale, and its resumption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


@pytest.mark.slow
def test_paper_experiment_runs_evaluates_reports_and_resumes(tmp_path):
    out = tmp_path / "paper"
    argv = [sys.executable, "-m", "fgrl.experiment.paper", "paper", "--seeds", "1", "--rounds", "1",
            "--episodes-per-round", "1", "--max-steps", "30", "--eval-episodes", "2", "--jobs", "2",
            "--n-step", "3", "--lam", "0.5", "--out", str(out)]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    for run in ("td3-env2", "fgrl"):  # every training's agents got the experiment's learning flags
        assert json.loads((out / "seed-0" / run / "config.json").read_text())["td3"]["n_step"] == 3
    assert json.loads((out / "seed-0" / "fgrl" / "config.json").read_text())["lam"] == 0.5  # FGRL's trainings only
    assert json.loads((out / "seed-0" / "fedavg" / "config.json").read_text())["algo"] == "fedavg"
    assert "seed 0 evaluated" in done.stdout  # as soon as its trainings were done
    evaluation = json.loads((out / "seed-0" / "eval.json").read_text())
    learned = {"TD3-env1", "TD3-env2", "TD3-env3", "TD3-env4", "FL-TD3", "FGRL"}
    assert set(evaluation) == learned | {"classical:dwa", "classical:tangent-bug"}  # the baselines beside them
    assert all(set(per_env) == {f"env{k}" for k in range(1, 7)} for per_env in evaluation.values())
    report = (out / "report.md").read_text()
    headings = (
        "Table 2",
        "Table 3",
        "Table 4",
        "Figure 6",
        "The paper's bar",
        "ordering",
        "How the other episodes ended",
        "Paired comparisons",
        "Where the models fail: success by detour",
    )
    for heading in headings:
        assert heading in report
    assert "| classical:dwa |" in report and "| env5 | FGRL vs classical:tangent-bug |" in report
    assert all(len(r["outcomes"]) == 2 for per_env in evaluation.values() for r in per_env.values())
    for k in ("6", "7", "8", "9", "-detours"):
        assert (out / f"figure{k}.png").read_bytes()[:4] == b"\x89PNG"
    stamp = (out / "seed-0" / "eval.json").stat().st_mtime_ns
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "6 of 6 trainings done; 0 to run" in again.stdout
    assert (out / "seed-0" / "eval.json").stat().st_mtime_ns == stamp  # nothing evaluated twice
    assert json.loads((out / "seed-0" / "provenance.json").read_text())["date"]
    assert "- seed-0: evaluated " in report  # which code and machine made the numbers
    from fgrl.task.config import TaskConfig

    assert f"- LiDAR: {TaskConfig().rays_per_beam} ray(s) per beam" in report  # the sensor the runs had
    assert "- FGRL's soft-update weight lambda (eq. 13): 0.5\n" in report

    _reuse_trains_fgrl_alone(argv, out, evaluation, tmp_path)
    _ship_chooses_cards_and_floors(argv, out, evaluation, tmp_path)

    # What the experiment's .gitignore keeps is enough to go on elsewhere: a clone that holds only
    # the tracked files trains and evaluates nothing again, and writes the same tables.
    def git(*a, cwd=out):
        return subprocess.run(["git", *a], cwd=cwd, capture_output=True, text=True, check=True).stdout

    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-qm", "record")
    kept = git("ls-files").split()
    assert "seed-0/eval.json" in kept and "seed-0/fgrl/agent0/episodes.csv" in kept and "seed-0/detours.json" in kept
    # of the heavy state only the evaluated models, one file per model: no checkpoint, buffer or log
    assert sorted(f for f in kept if f.endswith(".pt")) == sorted(f"seed-0/models/{label}.pt" for label in learned)
    assert not [f for f in kept if f.endswith(".log") or "/replay/" in f], kept
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(out), str(clone)], check=True)
    argv_clone = [*argv[:-1], str(clone)]
    resumed = subprocess.run(argv_clone, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0 and "6 of 6 trainings done; 0 to run" in resumed.stdout, resumed.stderr
    table = report[report.index("## Table 2") : report.index("## Figure 6") if "## Figure 6" in report else None]
    assert table in (clone / "report.md").read_text()
    # a clone ships the same files; a model no seed kept is said, and nothing is written
    shipped = subprocess.run([*argv[:3], "ship", str(clone), "--to", str(tmp_path / "m2")], capture_output=True,
                             text=True)  # fmt: skip
    assert shipped.returncode == 0, shipped.stderr
    assert (tmp_path / "m2" / "fgrl.pt").read_bytes() == (tmp_path / "models" / "fgrl.pt").read_bytes()
    (clone / "seed-0" / "models" / "FL-TD3.pt").unlink()
    refused = subprocess.run([*argv[:3], "ship", str(clone), "--to", str(tmp_path / "m3")], capture_output=True,
                             text=True)  # fmt: skip
    assert refused.returncode == 2 and "no seed's FL-TD3 model file is here" in refused.stderr, refused.stderr
    assert not (tmp_path / "m3").exists()


def _reuse_trains_fgrl_alone(argv, out, evaluation, tmp_path):
    """FGRL again with another lambda, the rest taken from the experiment in out: only FGRL trains."""
    other = tmp_path / "lam09"
    argv_other = [*argv[:-3], "0.9", "--out", str(other), "--reuse-from", str(out)]
    assert argv[-4:-2] == ["--lam", "0.5"]
    again = subprocess.run(argv_other, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    assert again.stdout.count("taken    seed 0") == 5 and again.stdout.count("started  seed 0") == 1
    assert "started  seed 0 fgrl" in again.stdout
    theirs = json.loads((other / "seed-0" / "eval.json").read_text())
    assert set(theirs) == set(evaluation) and theirs["TD3-env3"] == evaluation["TD3-env3"]
    assert theirs["FL-TD3"] == evaluation["FL-TD3"]
    taken_model = other / "seed-0" / "models" / "FL-TD3.pt"  # what a later ship of this record copies
    assert taken_model.read_bytes() == (out / "seed-0" / "models" / "FL-TD3.pt").read_bytes()
    assert json.loads((other / "seed-0" / "fgrl" / "config.json").read_text())["lam"] == 0.9
    assert "taken with --reuse-from" in (other / "report.md").read_text()
    refused = subprocess.run([*argv_other[:-4], "--out", str(tmp_path / "x"), "--rounds", "2", "--reuse-from",
                              str(out)], capture_output=True, text=True)  # fmt: skip
    assert refused.returncode == 2 and "it ran with rounds 1" in refused.stderr, refused.stderr


def _ship_chooses_cards_and_floors(argv, out, evaluation, tmp_path):
    """Shipping: each model's file, its card, the check's floor from the record's own outcomes."""
    models = tmp_path / "models"
    shipped = subprocess.run([*argv[:3], "ship", str(out), "--to", str(models)], capture_output=True, text=True)
    assert shipped.returncode == 0, shipped.stderr
    card = json.loads((models / "card.json").read_text())
    assert sorted(p.name for p in models.glob("*.pt")) == sorted(m["file"] for m in card["models"])
    assert {m["file"] for m in card["models"]} == {"td3-env1.pt", "td3-env2.pt", "td3-env3.pt", "td3-env4.pt",
                                                    "fl-td3.pt", "fgrl.pt"}  # fmt: skip
    fgrl = next(m for m in card["models"] if m["model"] == "FGRL")
    record = evaluation["FGRL"]["env1"]["outcomes"]
    assert fgrl["check"]["episodes"] == len(record) and fgrl["seed"] == 0
    assert fgrl["check"]["floor"] == pytest.approx(record.count("s") / len(record) - 0.05)
    assert "--lam 0.5" in fgrl["command"] and "--resume" not in fgrl["command"]
    assert "| FGRL | `fgrl.pt` | 0 |" in (models / "README.md").read_text()


def test_the_shipped_seed_is_the_one_nearest_the_mean_over_seeds():
    from fgrl.experiment.ship import closest_seed

    runs = {0: {"env1": 0.9, "env5": 0.5}, 1: {"env1": 0.95, "env5": 0.7}, 2: {"env1": 1.0, "env5": 0.9}}
    assert closest_seed(runs) == (1, pytest.approx(0.0))
    assert closest_seed({3: {"env1": 0.5}, 4: {"env1": 0.7}})[0] == 3  # a tie goes to the lower seed
    # with seed 1's model lost: the nearest of those kept, to the mean over all three
    lost = {0: {"env1": 0.5}, 1: {"env1": 0.8}, 2: {"env1": 0.9}}
    assert closest_seed(lost)[0] == 1 and closest_seed(lost, among={0, 2}) == (2, pytest.approx(0.9 - 2.2 / 3))


def test_the_report_checks_the_papers_bar_and_ordering_on_the_seed_means():
    from fgrl.experiment.results import bar_lines, ordering

    def runs(*rates):  # one evaluation per seed
        return [{"success_rate": r} for r in rates]

    evals = {"FL-TD3": {"env1": runs(0.96, 0.94), "env2": runs(1.0, 1.0), "env5": runs(0.9, 0.8)},
             "FGRL": {"env1": runs(0.95, 0.95), "env2": runs(0.97, 0.92), "env5": runs(0.9, 0.9)},
             "TD3-env1": {"env5": runs(0.8, 0.84)}}  # fmt: skip
    fl, fgrl = bar_lines(evals, ("env1", "env2"))
    assert fl == "- FL-TD3: env1 95%, env2 100%: the bar of 95% is reached in every one."
    assert fgrl == "- FGRL: env1 95%, env2 94%: the bar of 95% is NOT reached in env2."
    assert ordering(evals, ("env5",)) == ["- env5: FGRL 90%, FL-TD3 85%, best TD3 82%: the paper's ordering holds."]
    del evals["TD3-env1"]  # a record of the federated trainings alone (--federated-only)
    assert ordering(evals, ("env5",)) == ["- env5: FGRL 90%, FL-TD3 85% (no TD3 alone in this record: FGRL above "
                                          "FL-TD3): the paper's ordering holds."]  # fmt: skip


@pytest.mark.slow
def test_settings_are_checked_first_and_kept_by_a_resumed_experiment(tmp_path):
    def experiment(*args):
        argv = [sys.executable, "-m", "fgrl.experiment.paper", "paper", "--out", str(tmp_path / "paper"), *args]
        return subprocess.run(argv, capture_output=True, text=True, timeout=60)

    bad = experiment("--robot", "r9")  # not a learning setting: the launcher's to set
    assert bad.returncode == 2 and "unrecognized arguments: --robot" in bad.stderr and not (tmp_path / "paper").exists()
    bad = experiment("--n-step", "0")
    assert bad.returncode == 2 and "--n-step must be >= 1" in bad.stderr and not (tmp_path / "paper").exists()
    bad = experiment("--lam", "1.5")
    assert bad.returncode == 2 and "--lam" in bad.stderr and not (tmp_path / "paper").exists()
    (tmp_path / "paper").mkdir()
    record = tmp_path / "paper" / "experiment.json"
    record.write_text(json.dumps({"learning": {"n_step": 3}, "rounds": 40}))  # from before --lam existed
    other = experiment("--report-only", "--n-step", "4")
    assert other.returncode == 2 and "was started with the learning flags --n-step 3" in other.stderr
    other = experiment("--report-only", "--lam", "0.5")  # the record's FGRL ran with the paper's 0.9
    assert other.returncode == 2 and "was started with --lam 0.9" in other.stderr
    other = experiment("--report-only", "--rounds", "20")
    assert other.returncode == 2 and "was started with --rounds 40" in other.stderr
    same = experiment("--report-only", "--rounds", "40")  # given as recorded, or left out: it goes on
    assert same.returncode == 0, same.stderr
    kept = json.loads(record.read_text())
    assert kept["learning"] == {"n_step": 3} and kept["lam"] == 0.9 and kept["episodes_per_round"] == 10
    assert kept["federated_only"] is False  # from before it existed: every training
    other = experiment("--report-only", "--federated-only")
    assert other.returncode == 2 and "was started with --federated-only False" in other.stderr
    record.write_text("[1, 2]")
    broken = experiment("--report-only")
    assert broken.returncode == 2 and "is not an experiment's configuration" in broken.stderr


@pytest.mark.slow
def test_a_kept_record_without_its_model_is_trained_again(tmp_path):
    from fgrl.experiment.paper import discard_if_stale
    from fgrl.experiment.record import finished, plan

    t = next(u for u in plan(1) if u.name == "td3-env1")
    d = t.run_dir(tmp_path)
    (d / "agent0").mkdir(parents=True)
    (d / "summary.json").write_text("{}")
    (d / "agent0" / "episodes.csv").write_text("episode\n0\n")
    assert not finished(t, tmp_path)  # trained once, but neither model nor evaluation is here
    discard_if_stale(t, tmp_path)
    assert not d.exists()
    (d / "agent0").mkdir(parents=True)
    (d / "agent0" / "checkpoint.pt").write_bytes(b"x")  # an interrupted run with its checkpoint: resumed
    discard_if_stale(t, tmp_path)
    assert (d / "agent0" / "checkpoint.pt").exists()


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


@pytest.mark.slow
def test_a_terminated_experiment_stops_every_training_it_started(tmp_path):
    out = tmp_path / "paper"
    argv = [sys.executable, "-m", "fgrl.experiment.paper", "paper", "--seeds", "1", "--rounds", "100",
            "--episodes-per-round", "1", "--max-steps", "30", "--jobs", "2", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("seed-0/*/agent0/checkpoint.pt")):  # a training is under way
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.2)
        started = _descendants(proc.pid)
        assert len(started) >= 4  # two launchers, their simulators and agents
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=120) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(1.0)
    alive = {p for p in started if Path(f"/proc/{p}").exists()}
    for p in alive:  # the test's own leftovers, by pid, so a failure leaves nothing behind
        os.kill(p, signal.SIGKILL)
    assert not alive, f"left running: {alive}"


def test_a_runs_own_record_is_not_an_uncommitted_change_of_the_code(tmp_path):
    from fgrl.experiment.paper import changed_besides

    record = tmp_path / "experiments" / "paper"
    own = " M experiments/paper/report.md\n M experiments/paper/seed-2/eval.json"
    assert not changed_besides(own, tmp_path, record)
    assert changed_besides(own + "\n M py/fgrl/rl/td3.py", tmp_path, record)
    assert changed_besides(" M experiments/paper-old/x.md", tmp_path, record)  # a sibling is not the record
    assert changed_besides(own, tmp_path, None)
    assert not changed_besides("", tmp_path, record)


def test_provenance_reads_git_status_as_git_writes_it(monkeypatch, tmp_path):
    """A tracked record changed by its own run is no change of the code, its first line too."""
    import subprocess

    from fgrl.experiment import paper

    answers = {"status": " M experiments/x/report.md\n M experiments/x/seed-0/eval.json\n",
               "rev-parse": "abc\n"}  # fmt: skip

    def git(argv, **_):
        out = str(tmp_path) + "\n" if argv[1:3] == ["rev-parse", "--show-toplevel"] else answers[argv[1]]
        return subprocess.CompletedProcess(argv, 0, out, "")

    monkeypatch.setattr(paper.subprocess, "run", git)
    assert paper.provenance(tmp_path / "experiments" / "x")["uncommitted_changes"] is False
    answers["status"] = " M py/fgrl/rl/td3.py\n M experiments/x/report.md\n"
    assert paper.provenance(tmp_path / "experiments" / "x")["uncommitted_changes"] is True


def test_growth_summary_measures_how_far_the_weighting_is_from_a_plain_average():
    from fgrl.experiment.comparisons import growth_summary

    def row(m, agent, g, eta, kept, arrived="1"):
        return {"round": str(m), "agent": agent, "arrived": arrived, "g": g, "eta": eta, "kept": kept}

    rows = [
        row(1, "a", "", "1.0", "1"), row(1, "b", "", "1.0", "1"),  # round 1: a plain average, not counted
        row(2, "a", "0.2", "0.55", "1"), row(2, "b", "-0.4", "0.40", "1"),
        row(11, "a", "0.4", "0.6", "1"), row(11, "b", "-2.5", "0.076", "0"),
        row(12, "a", "", "0.0", "0"), row(12, "b", "", "", "0", arrived="0"),  # degraded; missing
    ]  # fmt: skip
    s = growth_summary(rows)
    assert set(s) == {"rounds 2-10", "rounds 11-"}
    early, late = s["rounds 2-10"], s["rounds 11-"]
    assert early["median_abs_g"] == pytest.approx(0.3) and early["median_top_share"] == pytest.approx(0.55 / 0.95)
    assert early["left_out"] == 0.0 and early["agent_rounds"] == 2
    # round 11: |g| 0.4 and 2.5, b left out; round 12: a arrived and was left out without a g, b missing
    assert late["median_abs_g"] == pytest.approx(1.45) and late["median_top_share"] == pytest.approx(1.0)
    assert late["left_out"] == pytest.approx(2 / 3) and late["agent_rounds"] == 3


def test_paired_comparison_counts_the_episodes_one_model_won_and_tests_the_split(tmp_path):
    from fgrl.experiment.comparisons import paired_counts, paired_lines, sign_test_p

    # episode by episode: both, first only (s/t), second only (c/s), both, neither (t/t), first only (s/c)
    assert paired_counts("sscsts", "stsstc") == (2, 1)
    assert paired_counts("sscts", "stssc") == (2, 2)
    with pytest.raises(ValueError):
        paired_counts("ss", "sss")
    assert sign_test_p(9, 1) == pytest.approx(2 * 11 / 1024)  # 2 * P(X >= 9), X ~ Bin(10, 1/2)
    assert sign_test_p(3, 3) == 1.0 and sign_test_p(0, 0) == 1.0
    # pooled over the seeds that have outcomes: seed-0 and seed-1; seed-2 is a record without them
    for k, (fgrl, fl) in enumerate([("ssssc", "sccct"), ("sssss", "ssscs"), (None, None)]):
        d = tmp_path / f"seed-{k}"
        d.mkdir()
        cell = {"success_rate": 0.5} if fgrl is None else None
        e = {m: {"env5": cell or {"success_rate": 0.5, "outcomes": o}} for m, o in (("FGRL", fgrl), ("FL-TD3", fl))}
        (d / "eval.json").write_text(json.dumps(e))
    lines = paired_lines(tmp_path, envs=("env5",))
    row = [line for line in lines if "FGRL vs FL-TD3" in line]
    p = sign_test_p(4, 0)
    assert row == [f"| env5 | FGRL vs FL-TD3 | 2 | 10 | 4 | 0 | {p:.3f} |"]
    assert not [line for line in lines if "TD3-env1" in line]  # no TD3 model in these records


def test_success_by_detour_pools_the_seeds_by_each_episodes_class(tmp_path):
    from fgrl.experiment.comparisons import detour_lines
    from fgrl.scenarios.detour import METHOD

    # Two seeds' evaluations and their layouts' detour ratios (kept, so nothing is computed).
    for seed, ratios, outcomes in ((0, [1.0, 1.1, 1.3, 2.5], "ssct"), (1, [1.0, 1.0, 1.0, 1.0], "sctt")):
        d = tmp_path / f"seed-{seed}"
        d.mkdir()
        (d / "eval.json").write_text(json.dumps({"FGRL": {"env4": {"outcomes": outcomes}}}))
        kept = {"layout_seed": 10_000 + seed, "method": METHOD, "ratios": {"env4": ratios}}
        (d / "detours.json").write_text(json.dumps(kept))
    lines = detour_lines(tmp_path, envs=("env4",))
    assert "| env4 | 1-1.05 (5) | 1.05-1.2 (1) | 1.2-1.5 (1) | 1.5-2 (0) | >= 2 (1) |" in lines
    assert "| FGRL | 40 | 100 | 0 | - | 0 |" in lines  # 2 of 5, 1 of 1, 0 of 1, none, 0 of 1
    # A cache of other layouts is not used: seed 1's is computed again for its own layout seed.
    (tmp_path / "seed-1" / "detours.json").write_text(json.dumps({"layout_seed": 5, "ratios": {"env4": [9.0] * 4}}))
    detour_lines(tmp_path, envs=("env4",))
    again = json.loads((tmp_path / "seed-1" / "detours.json").read_text())
    assert again["layout_seed"] == 10_001 and len(again["ratios"]["env4"]) == 4 and min(again["ratios"]["env4"]) >= 1


def test_an_experiment_on_the_concave_set_trains_and_reports_its_own_scenarios(tmp_path):
    from fgrl.experiment.record import plan
    from fgrl.experiment.report import write_report

    trainings = plan(1, "concave")
    assert [t.name for t in trainings] == ["td3-env1", "td3-env2", "td3-env3", "td3-concave-walls", "fedavg", "fgrl"]
    assert trainings[-1].envs == ("env1", "env2", "env3", "concave-walls")
    scenarios = ("env1", "env2", "env3", "concave-walls", "concave-crosses", "concave-bays")
    result = {"success_rate": 0.5, "collision_rate": 0.5, "timeout_rate": 0.0, "avg_success_steps": 200,
              "outcomes": "sc"}  # fmt: skip
    (tmp_path / "seed-0").mkdir()
    (tmp_path / "seed-0" / "eval.json").write_text(json.dumps({t.label: dict.fromkeys(scenarios, result)
                                                               for t in trainings}))  # fmt: skip
    (tmp_path / "experiment.json").write_text(json.dumps({"scenarios": "concave", "eval_episodes": 2}))
    write_report(tmp_path, trainings)
    report = (tmp_path / "report.md").read_text()
    assert "Scenario set: concave" in report
    assert "## Table 3: concave-crosses (unfamiliar)" in report and "## Table 4: concave-bays (unfamiliar)" in report
    assert "| TD3-concave-walls | 50 ± 0% |" in report
    assert "paper (success / steps)" not in report  # the paper's figures belong to its own set
    assert "- concave-bays: FGRL 50%, FL-TD3 50%, best TD3 50%" in report
    assert (tmp_path / "figure9.png").read_bytes()[:4] == b"\x89PNG"
