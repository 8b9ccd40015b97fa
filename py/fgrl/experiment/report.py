"""The report of fgrl-experiment paper: the paper's Tables 2-4 and Figures 6-9 from what ran."""

from __future__ import annotations

import csv
import json
import statistics
from pathlib import Path

import matplotlib

from fgrl.task.config import EVAL_LAYOUT_SEED

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.stats import binomtest  # noqa: E402

from fgrl.federated.strategy import FGRL  # noqa: E402
from fgrl.files import atomic_write_text  # noqa: E402
from fgrl.paths import in_repository  # noqa: E402
from fgrl.run.plots import read_episodes  # noqa: E402
from fgrl.scenarios import DEFAULT_SET, LayoutGenerator, ScenarioSet, resolve, scenario_sets
from fgrl.scenarios.detour import DETOUR_BINS, METHOD, bin_label, detour_bin, detour_ratio, success_by_class

# The paper's figures (docs/contract.md): success [%] and average successful steps, in its own
# (convex) setting; another set's tables have no paper column.
PAPER = {
    "TD3": {"familiar": "94-96% / 444-482", "env5": "0-92% / 505-523", "env6": "0-14%"},
    "FL-TD3": {"familiar": "99-100% / 439-447", "env5": "96% / 404", "env6": "31%"},
    "FGRL": {"familiar": "100% / 430-440", "env5": "100% / 349", "env6": "79%"},
}
PAPER_SET = "convex"


def _family(label: str) -> str:
    return "TD3" if label.startswith("TD3") else label


def ordered(labels) -> list[str]:
    """The models as the tables list them: the TD3 ones in the order given (the set's), then
    FL-TD3, then FGRL."""
    rank = {"TD3": 0, "FL-TD3": 1, "FGRL": 2}
    return sorted(dict.fromkeys(labels), key=lambda m: rank.get(_family(m), 3))


def experiment_set(out: Path) -> ScenarioSet:
    """The scenario set the experiment in `out` trains and evaluates on (experiment.json's
    scenarios; a record from before sets ran on the convex names)."""
    try:
        name = json.loads((out / "experiment.json").read_text()).get("scenarios", DEFAULT_SET)
    except (OSError, ValueError):
        name = DEFAULT_SET
    return scenario_sets()[name]


def load_evaluations(out: Path) -> dict[str, dict[str, list[dict]]]:
    """label -> env -> one result per seed."""
    acc: dict[str, dict[str, list[dict]]] = {}
    for path in sorted(out.glob("seed-*/eval.json")):
        for label, per_env in json.loads(path.read_text()).items():
            for env, r in per_env.items():
                acc.setdefault(label, {}).setdefault(env, []).append(r)
    return acc


def _stat(results: list[dict], key: str, scale: float = 1.0) -> tuple[float, float] | None:
    xs = [r[key] * scale for r in results if r.get(key) is not None]
    if not xs:
        return None
    return float(np.mean(xs)), float(np.std(xs))


def _fmt(stat, pct: bool) -> str:
    if stat is None:
        return "-"
    m, s = stat
    return f"{m:.0f} ± {s:.0f}%" if pct else f"{m:.0f} ± {s:.0f}"


def table(evals, envs: tuple[str, ...], paper_key: str | None) -> str:
    """Success and steps per model; with the paper's figure for its key (None: no paper column)."""
    paper = " paper (success / steps) |" if paper_key else ""
    head = "| model | " + " | ".join(f"{e} success | {e} steps" for e in envs) + " |" + paper
    lines = [head, "|" + "---|" * (2 * len(envs) + 1 + bool(paper_key))]
    for label in ordered(evals):
        cells = []
        for e in envs:
            rs = evals[label].get(e, [])
            cells += [_fmt(_stat(rs, "success_rate", 100), True), _fmt(_stat(rs, "avg_success_steps"), False)]
        figure = f" {PAPER[_family(label)][paper_key]} |" if paper_key else ""
        lines.append(f"| {label} | " + " | ".join(cells) + " |" + figure)
    return "\n".join(lines)


def failures_table(evals, envs: tuple[str, ...]) -> str:
    """How the episodes that did not succeed ended: collision % / timeout %, means over seeds."""
    lines = ["| model | " + " | ".join(envs) + " |", "|" + "---|" * (len(envs) + 1)]
    for label in ordered(evals):
        cells = []
        for e in envs:
            rs = evals[label].get(e, [])
            c, t = _stat(rs, "collision_rate", 100), _stat(rs, "timeout_rate", 100)
            cells.append("-" if c is None or t is None else f"{c[0]:.0f} / {t[0]:.0f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def training_figure(out: Path, trainings, path: Path) -> None:
    """Figure 6: success rate per round, mean and standard deviation over seeds, per training."""
    by_name: dict[str, list[np.ndarray]] = {}
    for t in trainings:
        d = t.run_dir(out)
        curves = []
        for k in range(t.agents):
            csv_path = d / f"agent{k}" / "episodes.csv"
            if csv_path.exists():
                ok = np.array([r["outcome"] == "success" for r in read_episodes(csv_path)], dtype=float)
                n = len(ok) // 10
                if n:
                    curves.append(ok[: n * 10].reshape(n, 10).mean(axis=1))
        if curves:
            n = min(len(c) for c in curves)
            by_name.setdefault(t.label, []).append(np.mean([c[:n] for c in curves], axis=0))
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for label in ordered(by_name):
        runs = by_name[label]
        n = min(len(r) for r in runs)
        a = np.array([r[:n] for r in runs])
        x = np.arange(1, n + 1)
        ax.plot(x, a.mean(axis=0), label=f"{label} ({len(runs)} seeds)")
        ax.fill_between(x, a.mean(axis=0) - a.std(axis=0), a.mean(axis=0) + a.std(axis=0), alpha=0.15)
    ax.set_xlabel("round (10 episodes; federated: mean over the four agents)")
    ax.set_ylabel("training success rate")
    ax.set_ylim(0, 1.05)
    if by_name:
        ax.legend(fontsize=7)
    else:
        ax.set_title("no training has ten episodes yet")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def bars(evals, envs: tuple[str, ...], path: Path, title: str) -> None:
    """Figures 7-9: success rate and average successful steps per model, mean over seeds with std."""
    labels = ordered(evals)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=110)
    width = 0.8 / max(len(envs), 1)
    for j, (key, scale, name) in enumerate((("success_rate", 100, "success rate [%]"),
                                            ("avg_success_steps", 1, "average successful steps"))):  # fmt: skip
        ax = axes[j]
        for i, e in enumerate(envs):
            stats = [_stat(evals[m].get(e, []), key, scale) or (0.0, 0.0) for m in labels]
            ax.bar(np.arange(len(labels)) + i * width, [s[0] for s in stats], width, yerr=[s[1] for s in stats],
                   label=e, capsize=2)  # fmt: skip
        ax.set_xticks(np.arange(len(labels)) + width * (len(envs) - 1) / 2, labels, rotation=30, fontsize=8)
        ax.set_ylabel(name)
        if len(envs) > 1:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _mean_success(evals, model: str, env: str) -> float:
    """A model's success % in env on the mean over the seeds (nan where it was not evaluated)."""
    return (_stat(evals[model].get(env, []), "success_rate", 100) or (float("nan"), 0))[0]


def ordering(evals, envs: tuple[str, ...]) -> list[str]:
    """Whether the paper's ordering (FGRL > FL-TD3 > every TD3 model) holds in each of envs (the
    unfamiliar scenarios)."""
    lines = []
    for env in envs:
        mean = {m: _mean_success(evals, m, env) for m in evals}
        td3 = max((v for m, v in mean.items() if m.startswith("TD3")), default=float("nan"))
        fgrl, fl = mean.get("FGRL", float("nan")), mean.get("FL-TD3", float("nan"))
        holds = fgrl > fl > td3
        lines.append(f"- {env}: FGRL {fgrl:.0f}%, FL-TD3 {fl:.0f}%, best TD3 {td3:.0f}%: the paper's ordering "
                     f"{'holds' if holds else 'does NOT hold'}.")  # fmt: skip
    return lines


PAPER_BAR = 95  # % greedy success the federated models must reach in each familiar scenario (the paper: 99-100)


def bar_lines(evals, envs: tuple[str, ...]) -> list[str]:
    """Whether FL-TD3's and FGRL's global models reach PAPER_BAR in each of envs (the familiar
    scenarios) on the mean over the evaluated seeds."""
    lines = []
    for model in ("FL-TD3", "FGRL"):
        if model not in evals:
            continue
        means = {env: _mean_success(evals, model, env) for env in envs}
        short = [env for env, m in means.items() if not m >= PAPER_BAR]
        cells = ", ".join(f"{env} {m:.0f}%" for env, m in means.items())
        verdict = "reached in every one" if not short else f"NOT reached in {', '.join(short)}"
        lines.append(f"- {model}: {cells}: the bar of {PAPER_BAR}% is {verdict}.")
    return lines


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


def paired_lines(out: Path, envs: tuple[str, ...]) -> list[str]:
    """FGRL against FL-TD3 and every TD3 model, and FL-TD3 against every TD3 model, on the
    very same episodes, pooled over the seeds whose eval.json has every episode's outcome."""
    seeds = []
    for path in sorted(out.glob("seed-*/eval.json")):
        try:
            seeds.append(json.loads(path.read_text()))
        except (OSError, ValueError):
            continue
    td3 = [m for m in ordered(m for e in seeds for m in e) if m.startswith("TD3")]
    pairs = [("FGRL", "FL-TD3"), *(("FGRL", t) for t in td3), *(("FL-TD3", t) for t in td3)]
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


def seed_detours(seed_dir: Path, envs: tuple[str, ...], episodes: int) -> dict[str, list[float]]:
    """The detour ratio (fgrl.scenarios.detour) of each evaluation layout of a seed, per env, kept in
    seed-S/detours.json: a seed's ratios are computed once (about 0.1 s a layout)."""

    seed = int(seed_dir.name.removeprefix("seed-"))
    cache = seed_dir / "detours.json"
    try:
        kept = json.loads(cache.read_text())
    except (OSError, ValueError):
        kept = {}
    if not isinstance(kept, dict) or (kept.get("layout_seed"), kept.get("method")) != (EVAL_LAYOUT_SEED + seed, METHOD):
        kept = {"layout_seed": EVAL_LAYOUT_SEED + seed, "method": METHOD, "ratios": {}}
    ratios = kept.setdefault("ratios", {})
    changed = False
    for env in envs:
        if len(ratios.get(env, [])) < episodes:
            s = resolve(env)
            gen = LayoutGenerator(s, seed=EVAL_LAYOUT_SEED + seed)
            ratios[env] = [min(detour_ratio(gen.layout(i), s.path_clearance), 1e9) for i in range(episodes)]
            changed = True
    if changed:
        kept["clearance"] = "the scenario's robot radius + collision distance"
        atomic_write_text(cache, json.dumps(kept) + "\n")
    return {env: ratios[env][:episodes] for env in envs}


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


def detour_figure(won: dict, layouts: dict, models: list[str], envs: tuple[str, ...], path: Path) -> None:
    """Success % against the detour class, a line per model, a panel per scenario."""

    cols = min(len(envs), 3)
    rows = -(-len(envs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.9 * rows), dpi=110, sharey=True, squeeze=False)
    for ax in axes.flat[len(envs) :]:
        ax.set_visible(False)
    for ax, env in zip(axes.flat, envs, strict=False):
        shown = [k for k in range(len(DETOUR_BINS)) if layouts.get((env, k))]
        for m in models:
            ax.plot(range(len(shown)), [100 * won.get((m, env, k), 0) / layouts[env, k] for k in shown], marker="o",
                    lw=2 if not m.startswith("TD3") else 1, label=m)  # fmt: skip
        ax.set_xticks(range(len(shown)), [f"{bin_label(k)}\n({layouts[env, k]})" for k in shown], fontsize=6)
        ax.set_title(env, fontsize=9)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("success [%]")
    axes.flat[0].legend(fontsize=6, loc="lower left")
    fig.suptitle("Success by detour: shortest way to the goal / straight distance (episodes)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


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


def _lidar_models(out: Path) -> list[int]:
    """The rays per beam the experiment's trainings ran with (each run's config.json; runs
    from before the option had 1; docs/simulator.md)."""
    found = set()
    for path in sorted(out.glob("seed-*/*/config.json")):
        try:
            found.add(int(json.loads(path.read_text()).get("rays_per_beam", 1)))
        except (OSError, ValueError, TypeError, AttributeError):
            continue
    return sorted(found)


def result_lines(out: Path, evals, group: ScenarioSet) -> list[str]:
    """Tables 2-4 and Figures 7-9 as the paper has them, for a set's familiar scenarios and each
    of its unfamiliar ones; the paper's column only in the paper's own set."""
    paper = group.name == PAPER_SET
    parts = [
        f"Scenario set: {group.name} ({', '.join(group.scenarios)}): {group.description}",
        "",
        "## Table 2: familiar environments",
        "",
        table(evals, group.familiar, "familiar" if paper else None),
        "",
    ]
    for k, env in enumerate(group.unfamiliar):
        parts += [f"## Table {3 + k}: {env} (unfamiliar)", "", table(evals, (env,), env if paper else None), ""]
    parts += ["## The paper's bar", "",
              f"The federated global models at {PAPER_BAR}% or more in each familiar scenario, on the mean over the "
              "evaluated seeds (the paper has 99-100%).", "", *bar_lines(evals, group.familiar), "",
              "## The paper's ordering", "", *ordering(evals, group.unfamiliar), "",
              "## How the other episodes ended", "",
              "Collision % / timeout % (means over seeds; success is the rest).", "",
              failures_table(evals, group.scenarios), "", *paired_lines(out, group.unfamiliar),
              *detour_lines(out, group.scenarios), *growth_lines(out)]  # fmt: skip
    bars(evals, group.familiar, out / "figure7.png", "Figure 7: familiar environments")
    figures = ["![Figure 7](figure7.png)"]
    for k, env in enumerate(group.unfamiliar):
        bars(evals, (env,), out / f"figure{8 + k}.png", f"Figure {8 + k}: {env}")
        figures.append(f"![Figure {8 + k}](figure{8 + k}.png)")
    return parts + figures + [""]


def write_report(out: Path, trainings) -> None:
    evals = load_evaluations(out)
    seeds = sorted({t.seed for t in trainings})
    config = json.loads((out / "experiment.json").read_text()) if (out / "experiment.json").exists() else {}
    parts = [f"# fgrl-experiment paper: {in_repository(out)}", "",
             f"Configuration: {json.dumps(config)}.", "",
             f"Seeds planned: {len(seeds)}; evaluated: {len(list(out.glob('seed-*/eval.json')))}. "
             "Every cell is the mean "
             f"± standard deviation over the evaluated seeds of {config.get('eval_episodes', '?')} greedy episodes per "
             "model and environment (the same episodes for every model of a seed). The paper's column is its own "
             "figure.", ""]  # fmt: skip
    for path in sorted(out.glob("seed-*/provenance.json")):
        try:
            p = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        dirty = " (with uncommitted changes)" if p.get("uncommitted_changes") else ""
        parts.append(f"- {path.parent.name}: evaluated {p.get('date')} on {p.get('host')} ({p.get('cpus')} CPUs), "
                     f"code {str(p.get('commit'))[:12]}{dirty}")  # fmt: skip
    rays = _lidar_models(out)
    if rays:
        parts.append(f"- LiDAR: {' and '.join(map(str, rays))} ray(s) per beam (`fgrl-sim --rays-per-beam`, "
                     "as each run's config.json records it)")  # fmt: skip
    lam = config.get("lam", FGRL.lam)  # a record from before --lam ran with the paper's value
    parts.append(f"- FGRL's soft-update weight lambda (eq. 13): {lam}" + (" (the paper's)" if lam == FGRL.lam else ""))
    if config.get("reuse_from"):
        parts.append(f"- TD3 alone and FL-TD3 (which do not depend on lambda): the trainings and evaluations of "
                     f"{config['reuse_from']}, taken with --reuse-from; FGRL trained here")  # fmt: skip
    parts.append("")
    if not evals:
        parts.append("No evaluation yet.")
    else:
        parts += result_lines(out, evals, experiment_set(out))
    training_figure(out, trainings, out / "figure6.png")
    parts += ["## Figure 6: training", "", "![Figure 6](figure6.png)", ""]
    atomic_write_text(out / "report.md", "\n".join(parts))
