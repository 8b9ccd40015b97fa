"""What a resumed run takes from its record and what a resume may change.

`fgrl-launch --run-dir D --resume` is the run D records: every setting comes from D's
configuration (config.json and its history). A flag given beside --resume must agree with the
record, or be one a resume may change: --rounds (a larger one trains the run on, a smaller one
ends it sooner; the change is appended to the history), and how the run is supervised and
watched (MAY_CHANGE).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from fgrl import runconfig
from fgrl.cli import flag
from fgrl.files import FileRefused, load_torch_file
from fgrl.run.config import LaunchConfig
from fgrl.scenarios import ScenarioError, expand

RECORDED = ("algo", "agents", "envs", "rounds", "episodes_per_round", "seed", "lam", "psi", "omega", "prefix",
            "lcm_url", "role", "agent_ids")  # fmt: skip
"""The LaunchConfig fields config.json records: what the run is."""

MAY_CHANGE = tuple(f.name for f in dataclasses.fields(LaunchConfig) if f.name not in RECORDED)
"""What a resume may set anew: where the run is, how long the aggregator waits, the evaluation at the
end, the device, the key file's path, the supervision (--max-restarts, --restart-delay) and the views
(--log, --foxglove)."""


def _cycled(envs: str, agents: int) -> list[str]:
    try:
        names = expand(envs, trained=True)
    except ScenarioError:
        return []
    return [names[k % len(names)] for k in range(agents)]


def recorded_settings(record: dict, given: dict, run_dir: Path) -> tuple[dict, dict, str]:
    """(the run's LaunchConfig fields, the changes to record, or what is refused) for a resume
    with the flags `given` of the run whose configuration is `record`."""
    settings, differ = {}, []
    for name in RECORDED:
        if name not in record:  # a record from before the field was recorded: the flag's, or the default
            continue
        kept = ",".join(record[name]) if name == "envs" else record[name]
        settings[name] = kept
        if name not in given:
            continue
        if name == "envs":
            same = _cycled(given[name], given.get("agents", record["agents"])) == record[name]
        elif name == "rounds":
            same = True  # how long the run trains is what a resume may change (recorded in the history)
        else:
            same = given[name] == kept
        if not same:
            differ.append(f"{flag(name)} {kept!r} (given {given[name]!r})")
        settings[name] = given[name]
    if differ:
        return settings, {}, f"{run_dir} was trained with {', '.join(differ)}: resume it with its own settings"
    changes = {"rounds": settings["rounds"]} if settings.get("rounds") != record.get("rounds") else {}
    return settings, changes, ""


def checkpoints_problem(run_dir: Path, names: list[str]) -> str:
    """Why a checkpoint this host would resume cannot be read (named by the processes' names:
    agentK, aggregator), or "": checked before anything starts, read as the processes read them."""
    for name in names:
        path = run_dir / name / ("aggregator.pt" if name == "aggregator" else "checkpoint.pt")
        if not path.is_file():
            continue
        what = "the aggregator's checkpoint" if name == "aggregator" else "an agent's checkpoint"
        try:
            state = load_torch_file(path, what)
        except FileRefused as exc:
            return str(exc)
        if not isinstance(state, dict) or ("round" if name == "aggregator" else "config") not in state:
            return f"{path}: not {what}"
    return ""


def record_of(run_dir: Path) -> dict | None:
    """The recorded configuration of the run in run_dir, or None for a run not yet created."""
    return runconfig.read_run(run_dir) if (run_dir / runconfig.FILE).is_file() else None
