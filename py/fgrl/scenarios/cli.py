"""fgrl-scenario: list, render and check scenarios."""

from __future__ import annotations

import argparse
import sys
import textwrap

from fgrl.scenarios import LayoutGenerator, ScenarioError, builtin_names, resolve


def _list(_args) -> int:
    for name in builtin_names():
        s = resolve(name)
        kinds = ", ".join(sorted(s.kinds))
        counts = sum(g.count[1] for g in s.obstacles)
        print(f"{name}  {'familiar  ' if s.familiar else 'unfamiliar'}  up to {counts:2d} obstacles  ({kinds})")
        print(textwrap.indent(textwrap.fill(s.description, 88), "      "))
    return 0


def _render(args) -> int:
    from fgrl.scenarios.render import render

    s = resolve(args.scenario)
    layout = LayoutGenerator(s, seed=args.seed).layout(args.index)
    render(layout, args.output, description=s.description)
    print(
        f"wrote {args.output}: {s.name}, seed {args.seed}, layout {args.index}, "
        f"{len(layout.obstacles)} obstacles, goal {layout.goal}"
    )
    return 0


def _gallery(args) -> int:
    from fgrl.scenarios.render import gallery

    layouts = []
    for name in builtin_names():
        s = resolve(name)
        layouts.append((LayoutGenerator(s, seed=args.seed).layout(0), "familiar" if s.familiar else "unfamiliar"))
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fgrl-scenario", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser("list", help="the shipped scenarios").set_defaults(run=_list)
    p = sub.add_parser("render", help="a PNG of one layout: arena, obstacles, start, goal, LiDAR beams")
    p.add_argument("scenario", help="a shipped scenario (env1..env6) or a scenario file")
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    p.add_argument("--index", type=int, default=0, help="which layout of that seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.set_defaults(run=_render)
    p = sub.add_parser("gallery", help="a PNG of one layout of each shipped scenario")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(run=_gallery)
    p = sub.add_parser("check", help="validate a scenario file and draw layouts from it")
    p.add_argument("file", help="a scenario file (or a shipped name)")
    p.add_argument("--layouts", type=int, default=20, help="layouts to draw (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(run=_check)
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except ScenarioError as exc:
        print(f"fgrl-scenario: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
