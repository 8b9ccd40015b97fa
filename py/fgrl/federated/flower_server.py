"""The ServerApp of a run over Flower's deployment engine: the run's strategy (its record's, as
the LCM aggregator builds it) under Flower, writing the same aggregator/ directory: rounds.csv,
TensorBoard's events, global.safetensors after every round and global-policy.pt at the end.

Its run configuration names the run directory (`run-dir`), whose config.json is the run."""

from __future__ import annotations

from pathlib import Path

import torch
from flwr.app import ArrayRecord, Context
from flwr.serverapp import Grid, ServerApp

from fgrl.federated import GLOBAL_FILE, ROUND_TIMEOUT_S
from fgrl.federated.aggregator import global_payload, save_global_policy
from fgrl.federated.flower import GrowthStrategy
from fgrl.federated.round_log import RoundLog
from fgrl.federated.strategy import strategy_of_run
from fgrl.files import atomic_write_bytes
from fgrl.runconfig import learning, read_run, roster

app = ServerApp()


@app.main()
def main(grid: Grid, context: Context) -> None:
    run_dir = Path(str(context.run_config["run-dir"]))
    record = read_run(run_dir)
    _, task = learning(record)
    out = run_dir / "aggregator"
    out.mkdir(parents=True, exist_ok=True)
    log = RoundLog(out, roster(record))
    deadline = float(record.get("round_timeout", ROUND_TIMEOUT_S))
    project_strategy = strategy_of_run(record)

    def on_round(m, outcome, results, rejected, wall_s) -> None:
        log.write(m, results, outcome, wall_s, rejected=rejected)
        following = project_strategy.configure_round(m + 1, outcome, deadline_s=deadline)
        atomic_write_bytes(out / GLOBAL_FILE, global_payload(outcome, following))
        print(f"round {m}: {len(results)} model(s), kept {[v.agent for v in outcome.verdicts if v.kept]}", flush=True)

    strategy = GrowthStrategy(project_strategy, rounds=int(record["rounds"]), deadline_s=deadline, on_round=on_round)
    try:
        # Round 1 has no global model (its configuration says keep): a placeholder the agents ignore.
        strategy.start(grid=grid, initial_arrays=ArrayRecord({"none": torch.zeros(1)}),
                       num_rounds=int(record["rounds"]), timeout=deadline)  # fmt: skip
        model = getattr(project_strategy, "global_model", None)
        if model is not None:
            save_global_policy(out / "global-policy.pt", model, task=task, keep_earlier="rounds",
                               rounds=int(record["rounds"]), algo=project_strategy.name)  # fmt: skip
    finally:
        log.close()
