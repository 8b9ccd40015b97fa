"""fgrl-bench scenarios: how long drawing one feasible layout takes, per environment.

layout_ms_p50 and layout_ms_p99 per shipped scenario, over --layouts layouts
(redraws of infeasible draws included), one thread.
"""

from __future__ import annotations

import time

import numpy as np

from fgrl.scenarios import LayoutGenerator, builtin_names, resolve


def add_arguments(p) -> None:
    p.add_argument("--layouts", type=int, default=500, help="layouts per environment (default 500)")
    p.add_argument("--seed", type=int, default=0)


def run(args) -> dict:
    out = {}
    for name in builtin_names():
        gen = LayoutGenerator(resolve(name), seed=args.seed)
        gen.layout(0)  # warm caches (mesh sections) outside the timing
        times, draws = [], []
        for i in range(1, args.layouts + 1):
            t0 = time.perf_counter()
            layout = gen.layout(i)
            times.append(time.perf_counter() - t0)
            draws.append(layout.draws)
        ms = np.array(times) * 1e3
        out[name] = {
            "layout_ms_p50": round(float(np.percentile(ms, 50)), 3),
            "layout_ms_p99": round(float(np.percentile(ms, 99)), 3),
            "draws_mean": round(float(np.mean(draws)), 3),
            "layouts": args.layouts,
        }
    out["layout_ms_p50_max"] = max(v["layout_ms_p50"] for k, v in out.items() if isinstance(v, dict))
    return out


def report(r: dict) -> list[str]:
    lines = []
    for name in builtin_names():
        v = r[name]
        lines.append(
            f"{name}: p50 {v['layout_ms_p50']:.2f} ms  p99 {v['layout_ms_p99']:.2f} ms  "
            f"({v['draws_mean']:.2f} draws per layout, {v['layouts']} layouts)"
        )
    return lines
