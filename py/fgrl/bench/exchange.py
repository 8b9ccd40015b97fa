"""fgrl-bench exchange: one aggregation round's weight exchange for four agents, on loopback.

round_exchange_s: from the moment four agents (one process each) start sending their
local models (actor, twin critics, targets: about 1.8 MB each) until every agent holds
the global model; the aggregator runs FGRL's arithmetic in between.
round_exchange_s_5pct_loss: the same with every process dropping 5% of the packets it sends.
Median of --rounds rounds each.
"""

from __future__ import annotations

import multiprocessing as mp
import statistics
import time

from fgrl.federated.aggregator import Aggregator
from fgrl.federated.client import FederatedClient
from fgrl.federated.strategy import FGRL
from fgrl.rl.config import TD3Config
from fgrl.rl.td3 import TD3
from fgrl.transport.netns import private_network_or_default

AGENTS = 4


def _agent(name: str, url, rounds: int, drop: float, go, done) -> None:

    client = FederatedClient(name, lcm_url=url, timeout_s=60.0, drop=drop, seed=hash(name) % 1000)
    model = TD3(28, 2, TD3Config(), seed=int(name[-1])).model_tensors()
    for m in range(1, rounds + 1):
        go.wait()
        update = client.exchange_round(m, 0.5, 400.0, model, episodes=10)
        done.put((name, m, time.perf_counter(), update is not None))
    end = time.monotonic() + 2.0  # keep answering re-requests for a moment
    while time.monotonic() < end:
        client.exchange.poll(0.01)
    client.close()


def measure(url, rounds: int, drop: float) -> list[float]:

    ctx = mp.get_context("spawn")
    go, done = ctx.Barrier(AGENTS + 1), ctx.Queue()
    names = [f"agent{k}" for k in range(AGENTS)]
    procs = [ctx.Process(target=_agent, args=(n, url, rounds, drop, go, done)) for n in names]
    for p in procs:
        p.start()
    agg = Aggregator(FGRL(), names, rounds=rounds, round_timeout_s=60.0, run_dir=None, lcm_url=url, drop=drop)
    times = []
    for _ in range(rounds):
        go.wait()
        t0 = time.perf_counter()
        agg.run_round()
        finished = [done.get(timeout=120) for _ in names]
        if not all(ok for *_, ok in finished):
            raise RuntimeError("an agent got no global model")
        times.append(max(t for _, _, t, _ in finished) - t0)
    for p in procs:
        p.join(30)
    agg.exchange.close()
    return times


def add_arguments(p) -> None:
    p.add_argument("--rounds", type=int, default=5, help="rounds per measurement")


def run(args) -> dict:
    with private_network_or_default() as url:
        clean = measure(url, args.rounds, 0.0)
        lossy = measure(url, args.rounds, 0.05)
    return {
        "round_exchange_s": round(statistics.median(clean), 3),
        "round_exchange_s_5pct_loss": round(statistics.median(lossy), 3),
        "round_exchange_s_all": [round(t, 3) for t in clean],
        "round_exchange_s_5pct_loss_all": [round(t, 3) for t in lossy],
        "agents": AGENTS,
    }


def report(r: dict) -> list[str]:
    return [
        f"one round's exchange, {r['agents']} agents: {r['round_exchange_s']:.3f} s (median), "
        f"{r['round_exchange_s_5pct_loss']:.3f} s with 5% of packets dropped"
    ]
