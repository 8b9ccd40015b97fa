"""Scenario sets: named lists of shipped scenarios, taken wherever a command takes a list.

A set is what an experiment trains and evaluates on: `convex` is the paper's setting,
`concave` goes beyond it. Its familiar scenarios (each file's `familiar = true`) are the
ones trained in; an evaluation takes the whole set. A comma-separated list may mix set
names, scenario names and scenario files.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from fgrl.scenarios.config import Scenario, ScenarioError, load_scenario

DATA = Path(__file__).resolve().parent / "data"
SETS_FILE = DATA / "sets.toml"
DEFAULT_SET = "convex"
"""The paper's own setting: what commands train and evaluate on unless told otherwise."""


@dataclass(frozen=True)
class ScenarioSet:
    """A named list of shipped scenarios."""

    name: str
    """What a command takes (fgrl-launch --envs concave)."""
    description: str
    """What fgrl-scenario list says of it."""
    scenarios: tuple[str, ...]
    """Its scenarios, familiar ones first as the file lists them."""
    familiar: tuple[str, ...]
    """Those trained in: the scenarios whose file says familiar = true."""

    @property
    def unfamiliar(self) -> tuple[str, ...]:
        return tuple(s for s in self.scenarios if s not in self.familiar)


def builtin_names() -> list[str]:
    """The shipped scenarios' names (their files' stems)."""
    return sorted(p.stem for p in DATA.glob("*.toml") if p != SETS_FILE)


def resolve(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (env3), or a user's scenario file by path."""
    text = str(name_or_path)
    if text in builtin_names():
        return load_scenario(DATA / f"{text}.toml")
    path = Path(text)
    if path.suffix != ".toml" and not path.exists():
        raise ScenarioError(
            f"{text}: neither a shipped scenario ({', '.join(builtin_names())}), a scenario set "
            f"({', '.join(scenario_sets())}) nor a file"
        )
    return load_scenario(path)


@lru_cache(maxsize=1)
def scenario_sets() -> dict[str, ScenarioSet]:
    """The shipped sets, by name, as data/sets.toml lists them."""
    try:
        data = tomllib.loads(SETS_FILE.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{SETS_FILE}: {exc}") from None
    known, sets = builtin_names(), {}
    for name, table in data.items():
        if not isinstance(table, dict) or set(table) != {"description", "scenarios"}:
            raise ScenarioError(f"{SETS_FILE}: [{name}] needs exactly description and scenarios")
        unknown = [s for s in table["scenarios"] if s not in known]
        if unknown or name in known:
            what = f"unknown scenarios {unknown}" if unknown else "the name of a scenario"
            raise ScenarioError(f"{SETS_FILE}: [{name}]: {what}")
        scenarios = tuple(table["scenarios"])
        familiar = tuple(s for s in scenarios if resolve(s).familiar)
        sets[name] = ScenarioSet(name, table["description"], scenarios, familiar)
    return sets


def sets_of(scenario: str) -> list[str]:
    """The sets a shipped scenario belongs to."""
    return [s.name for s in scenario_sets().values() if scenario in s.scenarios]


def expand(names: str, *, trained: bool) -> list[str]:
    """The scenarios a comma-separated list of set names, scenario names and files means;
    a set gives its familiar scenarios when they are to be trained in (`trained`), else all
    of them. Each scenario is checked (ScenarioError names what is wrong)."""
    out: list[str] = []
    for item in (e.strip() for e in names.split(",")):
        if not item:
            continue
        found = scenario_sets().get(item)
        members = (found.familiar if trained else found.scenarios) if found else (item,)
        for m in members:
            resolve(m)
            out.append(m)
    if not out:
        raise ScenarioError(f"{names!r} names no scenario")
    return out
