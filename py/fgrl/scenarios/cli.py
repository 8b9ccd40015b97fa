"""fgrl-scenario: list, render and check scenarios."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path

from fgrl.files import atomic_write_text
from fgrl.scenarios import LayoutGenerator, ScenarioError, builtin_names, resolve, scenario_sets, sets_of
from fgrl.scenarios.detour import (
    DETOUR_BINS,
    any_success,
    bin_label,
    detour_bin,
    detour_ratio,
    ratio_of,
    success_by_class,
    way_with_refinement,
)
from fgrl.scenarios.generator import STREAMS
from fgrl.scenarios.render import gallery, render


def _list(_args) -> int:
    print("sets (fgrl-launch --envs SET trains in its familiar scenarios, fgrl-eval --envs SET evaluates all):")
    for group in scenario_sets().values():
        print(f"  {group.name}: {', '.join(group.scenarios)}")
        print(textwrap.indent(textwrap.fill(group.description, 84), "      "))
    print("\nscenarios:")
    width = max(len(n) for n in builtin_names())
    for name in _in_set_order():
        s = resolve(name)
        kinds = ", ".join(sorted(s.kinds))
        counts = sum(g.count[1] for g in s.obstacles)
        member = ", ".join(sets_of(name)) or "no set"
        print(f"  {name:<{width}}  {member:<15}  {'familiar  ' if s.familiar else 'unfamiliar'}  "
              f"up to {counts:2d} obstacles  ({kinds})")  # fmt: skip
        print(textwrap.indent(textwrap.fill(s.description, 84), " " * (width + 4)))
    return 0


def _in_set_order() -> list[str]:
    """The shipped scenarios, each once: the sets' in their order, then any in no set."""
    names = [n for group in scenario_sets().values() for n in group.scenarios]
    names += builtin_names()
    return list(dict.fromkeys(names))


def _render(args) -> int:

    s = resolve(args.scenario)
    layout = LayoutGenerator(s, seed=args.seed, stream=args.stream).layout(args.index)
    way, detour = None, ""
    if args.way:
        length, way = way_with_refinement(layout, s.path_clearance)
        detour = f"; shortest way {length:.2f} m keeping {s.path_clearance:g} m (detour {ratio_of(layout, length):.2f})"
    render(layout, args.output, description=s.description, way=way)
    print(
        f"wrote {args.output}: {s.name}, seed {args.seed}, layout {args.index}, "
        f"{len(layout.obstacles)} obstacles, goal {layout.goal}{detour}"
    )
    return 0


def _gallery(args) -> int:

    layouts = []
    for name in _in_set_order():
        s = resolve(name)
        caption = f"{', '.join(sets_of(name)) or 'no set'}, {'familiar' if s.familiar else 'unfamiliar'}"
        layouts.append((LayoutGenerator(s, seed=args.seed).layout(0), caption))
    gallery(layouts, args.output)
    print(f"wrote {args.output}")
    return 0


def _check(args) -> int:
    s = resolve(args.file)
    gen = LayoutGenerator(s, seed=args.seed)
    draws = [gen.layout(i).draws for i in range(args.layouts)]
    print(
        f"{args.file}: ok: {s.name}, {len(s.obstacles)} obstacle groups ({', '.join(sorted(s.kinds))}); "
        f"{args.layouts} feasible layouts, {sum(draws) / len(draws):.2f} draws each on average"
    )
    return 0


def _detours(args) -> int:

    s = resolve(args.scenario)
    if args.layouts < 1 or not args.cell > 0:
        print("fgrl-scenario: error: --layouts must be >= 1 and --cell > 0", file=sys.stderr)
        return 2
    clearance = s.path_clearance if args.clearance is None else args.clearance
    if args.stream is None:
        args.stream = _stream_of(args.eval or [], s.name)
    models = _outcomes(args, s.name) if args.eval else {}
    if models is None:
        return 2
    if len(models) > 1:
        models[ANY_MODEL] = any_success([letters[: args.layouts] for letters in models.values()])
    gen = LayoutGenerator(s, seed=args.seed, stream=args.stream)
    ratios = []
    for i in range(args.layouts):
        ratios.append(detour_ratio(gen.layout(i), clearance, cell=args.cell))
        if sys.stderr.isatty():
            print(f"\r{s.name}: layout {i + 1}/{args.layouts}", end="", file=sys.stderr, flush=True)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    bins = [detour_bin(r) for r in ratios]
    names = list(models)
    print(f"{s.name}, {args.stream} stream seed {args.seed}, {args.layouts} layouts: shortest way to the goal "
          f"keeping {clearance:g} m "
          "over the straight distance (detour)" + (", and each model's success there" if names else ""))  # fmt: skip
    header = ["detour", "layouts", *names]
    tallies = {name: success_by_class(bins, models[name]) for name in names}
    rows = []
    for k in range(len(DETOUR_BINS)):
        size = bins.count(k)
        cells = [bin_label(k), f"{size} ({100 * size / len(ratios):.0f}%)"]
        for name in names:
            won, episodes = tallies[name][k]
            cells.append(f"{100 * won / episodes:.0f}%" if episodes else "-")
        rows.append(cells)
    if names:
        cells = ["all", f"{len(ratios)} (100%)"]
        for name in names:
            won = sum(won for won, _ in tallies[name])
            cells.append(f"{100 * won / len(ratios):.0f}%")
        rows.append(cells)
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows, strict=True)]
    for line in (header, *rows):
        print("  ".join(str(c).rjust(w) for c, w in zip(line, widths, strict=True)))
    if args.json:
        report = {"scenario": s.name, "seed": args.seed, "stream": args.stream, "clearance": clearance,
                  "cell": args.cell,
                  "bins": list(DETOUR_BINS), "detour_ratio": [r if r != float("inf") else None for r in ratios],
                  "success_by_bin": {n: [r[2 + j] for r in rows[: len(DETOUR_BINS)]] for j, n in enumerate(names)},
                  "success": {n: rows[-1][2 + j] for j, n in enumerate(names)}}  # fmt: skip
        atomic_write_text(args.json, json.dumps(report) + "\n")
    return 0


ANY_MODEL = "any model"
"""The column, with two or more models, of the episodes some model won (detour.any_success)."""


def _stream_of(paths: list[str], scenario: str) -> str:
    """The layout stream the fgrl-eval JSONs drew the scenario's episodes from (train when they do
    not say, as before streams; several: the first, and _outcomes_of refuses the others)."""
    for path in paths:
        try:
            for per_env in json.loads(Path(path).read_text()).values():
                if scenario in per_env:
                    return per_env[scenario].get("layout_stream", "train")
        except (OSError, ValueError, AttributeError, TypeError):
            continue  # said by _outcomes_of
    return "train"


def _outcomes(args, scenario: str) -> dict[str, str] | None:
    """Each model's outcome letters in `scenario` from the fgrl-eval JSONs, or None (said why)."""
    letters: dict[str, str] = {}
    for path in args.eval:
        found = _outcomes_of(path, scenario, args)
        if found is None:
            return None
        for m, model_letters in found.items():
            # The same name in two files (two runs' policy.pt, say) is two models: the file tells them apart.
            letters[m if m not in letters and m != ANY_MODEL else f"{path}:{m}"] = model_letters
    return letters


def _outcomes_of(path: str, scenario: str, args) -> dict[str, str] | None:
    try:
        evaluation = json.loads(Path(path).read_text())
        found = {m: per_env[scenario] for m, per_env in evaluation.items() if scenario in per_env}
        letters = {m: r["outcomes"] for m, r in found.items()}
    except (OSError, ValueError, AttributeError, TypeError, KeyError) as exc:
        print(f"fgrl-scenario: error: {path} is not an fgrl-eval JSON with outcomes ({exc!r})", file=sys.stderr)
        return None
    if not letters:
        print(f"fgrl-scenario: error: {path} has no model evaluated in {scenario}", file=sys.stderr)
        return None
    for m, r in found.items():
        if len(letters[m]) < args.layouts:
            print(f"fgrl-scenario: error: {m} ran {len(letters[m])} episodes of {scenario} in {path}, "
                  f"fewer than --layouts {args.layouts}", file=sys.stderr)  # fmt: skip
            return None
        if r.get("layout_seed", args.seed) != args.seed:
            print(f"fgrl-scenario: error: {path} evaluated {m} on layout seed {r['layout_seed']}, not --seed "
                  f"{args.seed}: its episodes are other layouts", file=sys.stderr)  # fmt: skip
            return None
        if r.get("layout_stream", "train") != args.stream:  # an fgrl-eval from before streams drew from train
            print(f"fgrl-scenario: error: {path} evaluated {m} on the {r.get('layout_stream', 'train')} layout stream, "
                  f"not --stream {args.stream}: its episodes are other layouts", file=sys.stderr)  # fmt: skip
            return None
    if any("layout_seed" not in r for r in found.values()):
        print(f"fgrl-scenario: note: {path} does not say its layout seed (an fgrl-eval from before it did): "
              f"its episodes are taken to be those of --seed {args.seed}", file=sys.stderr)  # fmt: skip
    return letters


STREAM_HELP = "layout stream: train (what training environments draw) or eval (fgrl-eval's default; default: train)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fgrl-scenario", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="the shipped scenario sets and scenarios").set_defaults(run=_list)
    p = sub.add_parser("render", help="a PNG of one layout: arena, obstacles, start, goal, LiDAR beams")
    p.add_argument("scenario", help="a shipped scenario (fgrl-scenario list) or a scenario file")
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    p.add_argument("--index", type=int, default=0, help="which layout of that seed (default 0)")
    p.add_argument("--stream", choices=STREAMS, default="train", help=STREAM_HELP)
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.add_argument(
        "--way", action="store_true", help="draw the shortest way to the goal at the robot's clearance (see detours)"
    )
    p.set_defaults(run=_render)
    p = sub.add_parser("gallery", help="a PNG of one layout of each shipped scenario, set by set")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(run=_gallery)
    p = sub.add_parser("check", help="validate a scenario file and draw layouts from it")
    p.add_argument("file", help="a scenario file (or a shipped name)")
    p.add_argument("--layouts", type=int, default=20, help="layouts to draw (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=_check)
    p = sub.add_parser(
        "detours",
        help="how far each layout's shortest way to the goal is from the straight line, and (--eval) where models fail",
        description="For each layout: the shortest path of the robot's centre from the start to the goal keeping "
        "--clearance from every obstacle and wall (a grid search, at most 3% longer than the true one) over the "
        "straight distance. Prints how many layouts fall in each detour class and, with --eval, each model's "
        "success in each class and in all (the episodes of an fgrl-eval run with the same --seed, episode i being "
        "layout i).",
    )
    p.add_argument("scenario", help="a shipped scenario (fgrl-scenario list) or a scenario file")
    p.add_argument("--seed", type=int, default=0, help="layout seed (fgrl-eval --seed; default 0)")
    p.add_argument("--stream", choices=STREAMS, default=None,
                   help="layout stream (fgrl-eval --stream; default: the --eval files', else train)")  # fmt: skip
    p.add_argument("--layouts", type=int, default=100, help="layouts 0..N-1 (default 100)")
    p.add_argument("--clearance", type=float, default=None,
                   help="what the centre keeps from obstacles [m] (default: the scenario's robot radius + "
                   "collision distance, the generator's feasibility rule)")  # fmt: skip
    p.add_argument("--cell", type=float, default=0.05, help="grid cell [m] (default 0.05)")
    p.add_argument("--eval", metavar="JSON", action="append",
                   help="an fgrl-eval --json file: each model's success per class; repeat it for models evaluated "
                   "apart on the same --seed. With two or more models, an 'any model' column: the episodes some "
                   "model won, the most that picking the best model for each episode could win")  # fmt: skip
    p.add_argument("--json", type=Path, help="write the ratios and the table here")
    p.set_defaults(run=_detours)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ScenarioError as exc:
        print(f"fgrl-scenario: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
