#!/usr/bin/env python3
"""Writes the shipped mesh files (py/fgrl/scenarios/data/meshes/) from the builders."""

from pathlib import Path

from fgrl.scenarios import shapes

OUT = Path(__file__).resolve().parents[1] / "py" / "fgrl" / "scenarios" / "data" / "meshes"

for name in ("shelf", "pallet_stack"):
    OUT.mkdir(parents=True, exist_ok=True)
    shapes.builtin_mesh(name).export(OUT / f"{name}.obj")
    print(OUT / f"{name}.obj")
