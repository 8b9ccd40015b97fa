"""FGRL with lambda 0.5 (this record) against FGRL with lambda 0.9 and FL-TD3 (experiments/paper-convex),
episode by episode: both records evaluate each seed on the same layouts (layout seed 10000 + seed).

    python experiments/paper-convex-lam05/compare.py    # from the repository root; prints compare.txt
"""

import json
from pathlib import Path

from fgrl.experiment.comparisons import paired_counts, sign_test_p

HERE = Path(__file__).parent
BASE = HERE.parent / "paper-convex"
ENVS = ("env1", "env2", "env3", "env4", "env5", "env6")


def evals(record: Path) -> dict[int, dict]:
    return {
        int(p.parent.name.split("-")[1]): json.loads(p.read_text()) for p in sorted(record.glob("seed-*/eval.json"))
    }


ours, base = evals(HERE), evals(BASE)
seeds = sorted(s for s in ours if "FGRL" in ours[s] and s in base)
models = {
    "FGRL lambda 0.5": {s: ours[s]["FGRL"] for s in seeds},
    "FGRL lambda 0.9": {s: base[s]["FGRL"] for s in seeds},
    "FL-TD3": {s: base[s]["FL-TD3"] for s in seeds},
}
print(f"seeds {seeds}, 100 greedy episodes per model, scenario and seed")
print("\nsuccess, mean over the seeds (per seed)")
print("| model | " + " | ".join(ENVS) + " |\n|---|" + "---|" * len(ENVS))
for name, per_seed in models.items():
    cells = []
    for env in ENVS:
        rates = [100 * per_seed[s][env]["success_rate"] for s in seeds]
        cells.append(f"{sum(rates) / len(rates):.0f}% ({'/'.join(f'{r:.0f}' for r in rates)})")
    print(f"| {name} | " + " | ".join(cells) + " |")
print("\npaired on the same episodes, pooled over the seeds: episodes only the first won / only the second; p")
print("| env | comparison | first only | second only | p |\n|---|---|---|---|---|")
for env in ENVS:
    for other in ("FGRL lambda 0.9", "FL-TD3"):
        a_only = b_only = 0
        for s in seeds:
            x, y = paired_counts(models["FGRL lambda 0.5"][s][env]["outcomes"], models[other][s][env]["outcomes"])
            a_only, b_only = a_only + x, b_only + y
        print(f"| {env} | FGRL lambda 0.5 vs {other} | {a_only} | {b_only} | {sign_test_p(a_only, b_only):.3f} |")
