"""The report's comparisons beyond the tables: paired sign tests between models, success by
how far a layout's way goes round, and the growth weights of the rounds."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

from scipy.stats import binomtest

from fgrl.classical import is_classical
from fgrl.experiment.figures import detour_figure
from fgrl.experiment.results import ordered
from fgrl.files import atomic_write_text
from fgrl.scenarios import LayoutGenerator, resolve
from fgrl.scenarios.detour import DETOUR_BINS, METHOD, bin_label, detour_bin, detour_ratio, success_by_class
from fgrl.task.config import EVAL_LAYOUT_SEED


def paired_counts(a: str, b: str) -> tuple[int, int]:
    """(episodes model a succeeded in and b did not, and the other way round), from two
    outcome strings of the same episodes (fgrl-eval's `outcomes`: one letter per episode)."""
    if len(a) != len(b):
        raise ValueError(f"outcomes of {len(a)} and {len(b)} episodes do not pair up")
    a_only = sum(x == "s" and y != "s" for x, y in zip(a, b, strict=True))
    b_only = sum(y == "s" and x != "s" for x, y in zip(a, b, strict=True))
    return a_only, b_only


def sign_test_p(a_only: int, b_only: int) -> float:
    """McNemar's exact test on the discordant episodes (a two-sided sign test): the chance of a
    split at least this uneven if each model were as likely as the other to be the one that
    succeeded. The episodes both models succeed or fail in say nothing about which is better."""

    n = a_only + b_only
    return 1.0 if n == 0 else float(binomtest(a_only, n, 0.5).pvalue)


def paired_lines(out: Path, envs: tuple[str, ...], pairs: list[tuple[str, str]] | None = None) -> list[str]:
    """FGRL against FL-TD3 and every TD3 model, FL-TD3 against every TD3 model, and every learned
    model against each classical baseline (or the `pairs` given), on the very same episodes, pooled
    over the seeds whose eval.json has every episode's outcome."""
    seeds = []
    for path in sorted(out.glob("seed-*/eval.json")):
        try:
            seeds.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue
    labels = ordered(m for e in seeds for m in e)
    td3 = [m for m in labels if m.startswith("TD3")]
    if pairs is None:
        pairs = [("FGRL", "FL-TD3"), *(("FGRL", t) for t in td3), *(("FL-TD3", t) for t in td3)]
        pairs += [(learned, c) for c in labels if is_classical(c) for learned in ("FGRL", "FL-TD3", *td3)]
    rows = []
    for env in envs:
        for a, b in pairs:
            a_only = b_only = episodes = used = 0
            for e in seeds:
                oa, ob = (e.get(m, {}).get(env, {}).get("outcomes") for m in (a, b))
                if oa is None or ob is None or len(oa) != len(ob):
                    continue
                x, y = paired_counts(oa, ob)
                a_only, b_only, episodes, used = a_only + x, b_only + y, episodes + len(oa), used + 1
            if used:
                rows.append(f"| {env} | {a} vs {b} | {used} | {episodes} | {a_only} | {b_only} | "
                            f"{sign_test_p(a_only, b_only):.3f} |")  # fmt: skip
    if not rows:
        return []
    return ["## Paired comparisons: the same episodes", "",
            "Every model of a seed meets the same episodes, so two models can be compared episode by episode: "
            "the episodes where one succeeded and the other did not decide which is better (McNemar's exact "
            "test, two-sided; pooled over the seeds with every episode's outcome in their eval.json). A small p "
            "says the difference is unlikely to be the luck of the episodes; it says nothing about other seeds' "
            "trainings, whose spread the tables' standard deviations show.", "",
            "| env | comparison | seeds | episodes | first succeeds, second fails | second succeeds, first fails "
            "| p |", "|---|---|---|---|---|---|---|", *rows, ""]  # fmt: skip


NO_WAY = 1e9
"""The detour ratio kept for a layout with no way at the clearance (JSON has no infinity)."""


def seed_detours(seed_dir: Path, envs: tuple[str, ...], episodes: int) -> dict[str, list[float]]:
    """The detour ratio of each evaluation layout of a seed, per env, kept in seed-S/detours.json."""
    seed = int(seed_dir.name.removeprefix("seed-"))
    return cached_detours(seed_dir / "detours.json", envs, episodes, layout_seed=EVAL_LAYOUT_SEED + seed)


def cached_detours(cache: Path, envs: tuple[str, ...], layouts: int, *, layout_seed: int,
                   stream: str = "train") -> dict[str, list[float]]:  # fmt: skip
    """The detour ratio (fgrl.scenarios.detour; NO_WAY for none) of layouts 0..layouts-1 of
    `layout_seed` on `stream`, per env, kept in `cache`: each is computed once (about 0.1 s a layout)."""
    try:
        kept = json.loads(cache.read_text())
    except (OSError, ValueError):
        kept = {}
    kind = (layout_seed, METHOD, stream)
    if not isinstance(kept, dict) or (kept.get("layout_seed"), kept.get("method"), kept.get("stream", "train")) != kind:
        kept = {"layout_seed": layout_seed, "method": METHOD, "ratios": {}}
        if stream != "train":  # the records' files, all of the train stream, say nothing of it
            kept["stream"] = stream
    ratios = kept.setdefault("ratios", {})
    changed = False
    for env in envs:
        if len(ratios.get(env, [])) < layouts:
            s = resolve(env)
            gen = LayoutGenerator(s, seed=layout_seed, stream=stream)
            ratios[env] = [min(detour_ratio(gen.layout(i), s.path_clearance), NO_WAY) for i in range(layouts)]
            changed = True
    if changed:
        kept["clearance"] = "the scenario's robot radius + collision distance"
        cache.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(cache, json.dumps(kept) + "\n")
    return {env: ratios[env][:layouts] for env in envs}


def detour_lines(out: Path, envs: tuple[str, ...]) -> list[str]:
    """Each model's success by how far the episode's shortest way to the goal is from the straight
    line (fgrl-scenario detours), pooled over the seeds whose eval.json has every outcome."""

    won: dict[tuple[str, str, int], int] = {}
    layouts: dict[tuple[str, int], int] = {}
    for path in sorted(out.glob("seed-*/eval.json")):
        try:
            evaluation = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        lengths = {len(r.get("outcomes", "")) for per_env in evaluation.values() for r in per_env.values()}
        if len(lengths) != 1 or 0 in lengths:
            continue  # an evaluation from before the outcomes were kept
        ratios = seed_detours(path.parent, envs, lengths.pop())
        for env in envs:
            bins = [detour_bin(r) for r in ratios[env]]
            for k in bins:
                layouts[env, k] = layouts.get((env, k), 0) + 1
            for model, per_env in evaluation.items():
                if env not in per_env:
                    continue
                for k, (wins, _) in enumerate(success_by_class(bins, per_env[env]["outcomes"])):
                    won[model, env, k] = won.get((model, env, k), 0) + wins
    if not layouts:
        return []
    classes = range(len(DETOUR_BINS))
    parts = ["## Where the models fail: success by detour", "",
             "Each evaluation episode's detour: its shortest way from the start to the goal keeping the robot's "
             "radius + collision distance from everything (0.7 m), over the straight distance (`fgrl-scenario "
             "detours`: 1 is a free straight line). Success % of each model in each class, pooled over the seeds; "
             "the header gives the episodes in the class.", ""]  # fmt: skip
    models = ordered(m for m, _, _ in won)
    detour_figure(won, layouts, models, envs, out / "figure-detours.png")
    parts += ["![Success by detour](figure-detours.png)", ""]
    for env in envs:
        header = [f"{bin_label(k)} ({layouts.get((env, k), 0)})" for k in classes]
        parts += [f"| {env} | " + " | ".join(header) + " |", "|---" * (len(header) + 1) + "|"]
        for m in models:
            cells = [f"{100 * won.get((m, env, k), 0) / layouts[env, k]:.0f}" if layouts.get((env, k)) else "-"
                     for k in classes]  # fmt: skip
            parts.append(f"| {m} | " + " | ".join(cells) + " |")
        parts.append("")
    return parts


def growth_summary(rows: list[dict], early_rounds: int = 10) -> dict[str, dict[str, float]]:
    """How far FGRL's growth weighting (eq. 10-12) is from a plain average, from one run's
    rounds.csv rows: per phase (rounds 2..early_rounds, and the rest), the median |g|, the
    median share of the global model that the round's most-weighted agent got (1/K would be
    a plain average), and the fraction of agent-rounds left out. Round 1 is a plain average
    by definition (eta_1 = 1) and is not counted."""
    phases: dict[str, dict[str, list[float]]] = {}
    by_round: dict[int, list[dict]] = {}
    for r in rows:
        by_round.setdefault(int(r["round"]), []).append(r)
    for m, rs in sorted(by_round.items()):
        if m == 1:
            continue
        phase = phases.setdefault(f"rounds 2-{early_rounds}" if m <= early_rounds else f"rounds {early_rounds + 1}-",
                                  {"g": [], "top": [], "left": []})  # fmt: skip
        arrived = [r for r in rs if r["arrived"] == "1"]
        # g is empty where eq. 10 has no value (an agent whose success fell to 0 is left out)
        phase["g"] += [abs(float(r["g"])) for r in arrived if r["g"] not in ("", None)]
        phase["left"] += [float(r["kept"] != "1") for r in arrived]
        etas = [float(r["eta"]) for r in arrived if r["kept"] == "1"]
        if etas and sum(etas) > 0:
            phase["top"].append(max(etas) / sum(etas))
    return {
        name: {
            "median_abs_g": statistics.median(v["g"]) if v["g"] else float("nan"),
            "median_top_share": statistics.median(v["top"]) if v["top"] else float("nan"),
            "left_out": sum(v["left"]) / len(v["left"]) if v["left"] else float("nan"),
            "agent_rounds": len(v["left"]),
        }
        for name, v in phases.items()
    }


def growth_lines(out: Path) -> list[str]:
    """The growth weights of every seed's FGRL run, for the report."""
    lines = []
    for path in sorted(out.glob("seed-*/fgrl/aggregator/rounds.csv")):
        try:
            with path.open() as f:
                rows = list(csv.DictReader(f))
            agents = len({r["agent"] for r in rows})
            summary = growth_summary(rows)
        except (OSError, ValueError, KeyError):
            continue
        for phase, v in summary.items():
            lines.append(f"| {path.parents[2].name} | {phase} | {v['agent_rounds']} | {v['median_abs_g']:.3f} | "
                         f"{v['median_top_share']:.3f} (plain average: {1 / max(1, agents):.3f}) | "
                         f"{v['left_out']:.0%} |")  # fmt: skip
    if not lines:
        return []
    return ["## FGRL's growth weights", "",
            "How far the growth-weighted average (eq. 10-12) is from a plain one: the median |g| of the agents' "
            "models, the median share of the round's global model that its most-weighted agent got, and the "
            "agent-rounds left out (eta <= Omega), from each seed's rounds.csv.", "",
            "| seed | rounds | agent-rounds | median abs(g) | median top share | left out |",
            "|---|---|---|---|---|---|", *lines, ""]  # fmt: skip
