"""Scenarios env1-env6: obstacle worlds built from 3D shapes, drawn fresh every episode."""

from __future__ import annotations

from pathlib import Path

from fgrl.scenarios.config import Scenario, ScenarioError, load_scenario
from fgrl.scenarios.generator import Layout, LayoutGenerator, PlacedObstacle

DATA = Path(__file__).resolve().parent / "data"


def builtin_names() -> list[str]:
    """The shipped scenarios, env1 ... env6."""
    return sorted(p.stem for p in DATA.glob("*.toml"))


def resolve(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (env3), or a user's scenario file by path."""
    text = str(name_or_path)
    if text in builtin_names():
        return load_scenario(DATA / f"{text}.toml")
    path = Path(text)
    if path.suffix != ".toml" and not path.exists():
        raise ScenarioError(f"{text}: neither a shipped scenario ({', '.join(builtin_names())}) nor a file")
    return load_scenario(path)


__all__ = [
    "Layout",
    "LayoutGenerator",
    "PlacedObstacle",
    "Scenario",
    "ScenarioError",
    "builtin_names",
    "load_scenario",
    "resolve",
]
