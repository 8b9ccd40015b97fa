"""Scenarios: obstacle worlds built from 3D shapes, drawn fresh every episode, and the sets
they form (convex env1-env6, the paper's; concave, beyond it)."""

from __future__ import annotations

from fgrl.scenarios.config import Scenario, ScenarioError, load_scenario
from fgrl.scenarios.generator import Layout, LayoutGenerator, PlacedObstacle
from fgrl.scenarios.sets import (
    DEFAULT_SET,
    ScenarioSet,
    builtin_names,
    expand,
    resolve,
    scenario_sets,
    sets_of,
)

__all__ = [
    "DEFAULT_SET",
    "Layout",
    "LayoutGenerator",
    "PlacedObstacle",
    "Scenario",
    "ScenarioError",
    "ScenarioSet",
    "builtin_names",
    "expand",
    "load_scenario",
    "resolve",
    "scenario_sets",
    "sets_of",
]
