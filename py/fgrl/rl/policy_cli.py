"""fgrl-policy: a policy file's header, and its export to ONNX for a robot without torch.

fgrl-policy show models/fgrl.onnx            (the task it was trained for, its layers, its metadata)
fgrl-policy export models/fgrl.pt --out models/fgrl.onnx
    (the actor's graph with the header as ONNX metadata; fgrl-drive and fgrl-eval run it with
    onnxruntime; the export is checked against the torch policy before it is kept)
fgrl-policy navigator models/fgrl.pt --out models/navigator.pt
    (the policy with the navigator's planner settings in its metadata: it loads as
    navigator:models/fgrl.pt does; export it to ONNX as any policy file)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from fgrl.navigator import Navigator
from fgrl.navigator.config import PlannerConfig
from fgrl.rl.onnx_policy import is_onnx_file
from fgrl.rl.policy import PolicyError, load_policy


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgrl-policy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True)
    show = sub.add_parser("show", help="print what a policy file says of itself (.pt or .onnx)")
    show.add_argument("model", help="a policy file (.pt, .onnx), a checkpoint or an SB3 model file")
    show.add_argument("--json", action="store_true", help="one JSON object instead of lines")
    export = sub.add_parser("export", help="write a torch policy as an ONNX file (needs torch and onnxscript)")
    export.add_argument("model", help="a policy file (.pt), an agent's checkpoint or an SB3 model file")
    export.add_argument("--out", type=Path, required=True, help="the .onnx file to write (replaced if it exists)")
    navigate = sub.add_parser("navigator", help="write a policy file that loads as the navigator over it")
    navigate.add_argument("model", help="a policy file (.pt)")
    navigate.add_argument("--out", type=Path, required=True, help="the .pt file to write (replaced if it exists)")
    return p


def navigator(model: str, out: Path) -> int:
    try:
        from fgrl.rl.torch_policy import save_navigator
    except ImportError as exc:
        print(f"fgrl-policy: error: navigator needs the training install's torch ({exc})", file=sys.stderr)
        return 2
    if out.suffix != ".pt":
        print(f"fgrl-policy: error: --out {out} must end in .pt (export it to .onnx after)", file=sys.stderr)
        return 2
    policy = load_policy(model)
    if isinstance(policy, Navigator) or not hasattr(policy, "actor"):
        print(f"fgrl-policy: error: {model} is not a learned policy file without a planner", file=sys.stderr)
        return 2
    save_navigator(out, policy, PlannerConfig(), navigator_of=str(model))
    print(f"wrote {out}: navigator:{model} with the planner's defaults (fgrl.navigator.config.PlannerConfig)")
    return 0


def export(model: str, out: Path) -> int:
    try:
        from fgrl.rl.torch_policy import CHECK_OBSERVATIONS, export_onnx
    except ImportError as exc:
        print(f"fgrl-policy: error: export needs the training install's torch ({exc})", file=sys.stderr)
        return 2
    if not is_onnx_file(out):
        print(f"fgrl-policy: error: --out {out} must end in .onnx (fgrl-drive tells the kinds apart by it)",
              file=sys.stderr)  # fmt: skip
        return 2
    policy = load_policy(model)
    if isinstance(policy, Navigator):  # its learned policy, whose metadata carries the planner's settings
        policy = policy.policy
    if not hasattr(policy, "actor"):
        print(f"fgrl-policy: error: {model} is not a learned policy with weights to export", file=sys.stderr)
        return 2
    error = export_onnx(policy, out)
    print(f"wrote {out} ({out.stat().st_size} bytes); largest |onnx - torch| over {CHECK_OBSERVATIONS} "
          f"observations: {error:.1e}")  # fmt: skip
    return 0


def show(model: str, as_json: bool) -> int:
    policy = load_policy(model)
    if not hasattr(policy, "task") or not hasattr(policy, "meta"):
        print(f"fgrl-policy: error: {model} is a controller, not a policy file", file=sys.stderr)
        return 2
    described = {"model": str(model), "kind": type(policy).__name__,
                 "observation_size": policy.task.observation_size, "task": dataclasses.asdict(policy.task),
                 "meta": policy.meta}  # fmt: skip
    if as_json:
        print(json.dumps(described, sort_keys=True, default=str))
        return 0
    print(f"{model}: {described['kind']}, {described['observation_size']} inputs -> 2 actions")
    for key, value in described["task"].items():
        print(f"  task.{key} = {value}")
    for key, value in described["meta"].items():
        print(f"  meta.{key} = {value}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.command == "export":
            return export(args.model, args.out)
        if args.command == "navigator":
            return navigator(args.model, args.out)
        return show(args.model, args.json)
    except PolicyError as exc:
        print(f"fgrl-policy: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
