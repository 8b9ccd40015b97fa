"""FGRL: federated growing reinforcement learning for mapless robot navigation."""

from __future__ import annotations

import importlib
from pathlib import Path

__version__ = "0.1.0"

# The LCM message classes live in the LCM package "fgrl", as lcm-gen names
# them, so generated code (which refers to nested types as fgrl.obstacle_t)
# and ours share this package. lcm-gen writes them under _lcm/fgrl/ at build
# time (`make sim`); they are never committed.
_GENERATED = Path(__file__).resolve().parent / "_lcm" / "fgrl"
if _GENERATED.is_dir():
    __path__.append(str(_GENERATED))  # noqa: F821  (the package's own __path__)
    for _module in sorted(_GENERATED.glob("*_t.py")):
        globals()[_module.stem] = getattr(importlib.import_module(f"{__name__}.{_module.stem}"), _module.stem)
