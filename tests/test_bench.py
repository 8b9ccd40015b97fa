"""fgrl-bench's contract: the last line of `--json` is one JSON object with the figures the docs name."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_train_bench_json_reports_every_figure_and_they_add_up():
    done = subprocess.run(
        [sys.executable, "-m", "fgrl.bench.cli", "train", "--json", "--seconds", "0.2", "--steps", "60"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r["benchmark"] == "train"
    for key in ("updates_per_s", "gemm_fraction", "gemm_ceiling", "products_ms", "optimiser_ms", "gemm_bound",
                "env_step_overhead", "sample_fraction", "env_overhead_without_sampling",
                "training_steps_per_s"):  # fmt: skip
        assert isinstance(r[key], float) and r[key] > 0.0, key
    # the same FLOPs over more time: the products and the optimiser take longer than the products
    assert r["gemm_bound"] < r["gemm_ceiling"]
    assert r["update_gflop"] == 0.4207  # the products of the 256-256 update, counted (and recorded: see the bench)
    assert 0.0 < r["env_overhead_without_sampling"] < r["env_step_overhead"] < 1.0
    assert r["env_overhead_without_sampling"] + r["sample_fraction"] == __import__("pytest").approx(
        r["env_step_overhead"], abs=2e-4
    )


@pytest.mark.slow
def test_peer_bench_compares_the_two_trainings_and_says_when_the_peer_is_missing(tmp_path):
    pytest.importorskip("stable_baselines3", reason="the [peer] extra (make sim installs it)")
    argv = [sys.executable, "-m", "fgrl.bench.cli", "peer", "--json", "--decisions", "60", "--updates", "20",
            "--rounds", "1"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout.strip().splitlines()[-1])
    for side in ("project", "sb3"):
        assert r[side]["training_decisions_per_s"] > 0 and r[side]["updates_per_s"] > 0
    p, s = r["project"], r["sb3"]
    assert r["training_decisions_per_s_ratio"] == pytest.approx(
        p["training_decisions_per_s"] / s["training_decisions_per_s"], rel=0.01
    )
    assert r["updates_per_s_ratio"] == pytest.approx(p["updates_per_s"] / s["updates_per_s"], rel=0.01)
    # Without Stable-Baselines3 importable, it says what is missing and exits 2.
    hide = tmp_path / "stable_baselines3"
    hide.mkdir()
    (hide / "__init__.py").write_text("raise ImportError('hidden for the test')\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path)}
    missing = subprocess.run([sys.executable, "-m", "fgrl.bench.cli", "peer", "--json"], capture_output=True,
                             text=True, timeout=120, env=env)  # fmt: skip
    assert missing.returncode == 2 and "[peer] extra" in missing.stderr


@pytest.mark.slow
def test_policy_bench_json_times_torch_onnx_and_the_memory():
    done = subprocess.run([sys.executable, "-m", "fgrl.bench.cli", "policy", "--json", "--decisions", "50"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r["benchmark"] == "policy" and r["decisions"] == 50
    for kind in ("torch", "onnx", "memory"):
        assert 0.0 < r[kind]["median_us"] <= r[kind]["p99_us"], kind


def test_navigator_bench_times_the_shipped_navigator_and_refuses_a_policy_that_drives_alone():
    argv = [sys.executable, "-m", "fgrl.bench.cli", "navigator", "--json", "--envs", "env1", "--episodes", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r["benchmark"] == "navigator" and r["model"] == "models/navigator.onnx" and r["episodes"] == 1
    assert r["decisions"] > 0 and 0 < r["median_ms"] <= r["p99_ms"] <= r["max_ms"]
    from fgrl.paths import SHIPPED_MODELS

    alone = [*argv[:-4], "--policy", str(SHIPPED_MODELS / "fgrl.onnx")]
    alone = subprocess.run(alone, capture_output=True, text=True, timeout=120)
    assert alone.returncode == 1 and "does not drive as the navigator" in alone.stderr, alone.stderr
