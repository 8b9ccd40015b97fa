"""The ServerApp of a run over Flower's deployment engine: the run's strategy (its record's, as
the LCM aggregator builds it) under Flower, writing the same aggregator/ directory: rounds.csv,
TensorBoard's events, global.safetensors after every round and global-policy.pt at the end.

Its run configuration names the run directory (`run-dir`), whose config.json is the run."""

from __future__ import annotations

import time
from pathlib import Path

import torch
from flwr.app import ArrayRecord, Context
from flwr.serverapp import Grid, ServerApp

from fgrl.federated import GLOBAL_FILE, ROUND_TIMEOUT_S
from fgrl.federated.aggregator import global_payload, load_aggregation, save_aggregation, save_global_policy
from fgrl.federated.flower import GrowthStrategy
from fgrl.federated.round_log import RoundLog
from fgrl.federated.strategy import strategy_of_run
from fgrl.files import atomic_write_bytes
from fgrl.runconfig import learning, read_run, roster, training_layouts

app = ServerApp()


def wait_for_sites(grid: Grid, count: int, timeout_s: float) -> int:
    """Waits until `count` sites are connected, or timeout_s [s]; how many are. A run's first round
    goes to every site that is in (Flower's min_available_nodes): a site that connected late, or was
    refused once before the server registered its key, would otherwise miss it."""
    deadline = time.monotonic() + timeout_s
    while (connected := len(list(grid.get_node_ids()))) < count and time.monotonic() < deadline:
        time.sleep(0.5)
    return connected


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

    resumed = load_aggregation(out, project_strategy, roster(record))  # a restarted run goes on from it
    log.keep_rounds_up_to(0 if resumed is None else resumed.round)
    done = 0 if resumed is None else resumed.round

    def on_round(m, outcome, results, rejected, wall_s) -> None:
        log.write(m, results, outcome, wall_s, rejected=rejected)
        save_aggregation(out, project_strategy, roster(record), outcome)
        following = project_strategy.configure_round(m + 1, outcome, deadline_s=deadline)
        atomic_write_bytes(out / GLOBAL_FILE, global_payload(outcome, following))
        print(f"round {m}: {len(results)} model(s), kept {[v.agent for v in outcome.verdicts if v.kept]}", flush=True)

    rounds = int(record["rounds"])
    strategy = GrowthStrategy(project_strategy, rounds=rounds, deadline_s=deadline, on_round=on_round, resumed=resumed)
    try:
        # Round 1 has no global model (its configuration says keep): a placeholder the agents ignore.
        model = None if resumed is None else resumed.global_model
        initial = ArrayRecord({"none": torch.zeros(1)} if model is None else dict(model))
        if rounds > done:
            sites = wait_for_sites(grid, len(roster(record)), deadline)
            print(f"{sites} of {len(roster(record))} site(s) connected; round {done + 1} begins", flush=True)
            strategy.start(grid=grid, initial_arrays=initial, num_rounds=rounds - done, timeout=deadline)
        model = getattr(project_strategy, "global_model", None)
        if model is not None:
            save_global_policy(out / "global-policy.pt", model, task=task, keep_earlier="rounds", rounds=rounds,
                               algo=project_strategy.name, training_layouts=training_layouts(record))  # fmt: skip
    finally:
        log.close()
