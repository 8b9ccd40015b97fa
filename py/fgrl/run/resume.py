"""What a resumed run takes from its record and what a resume may change.

`fgrl-launch --run-dir D --resume` is the run D records: every setting comes from D's
configuration (config.json and its history). A flag given beside --resume must agree with the
record, or be one a resume may change, as LaunchConfig's field metadata says: the resumable
settings (--rounds: a larger one trains the run on, a smaller one ends it sooner; the round's
deadline, the evaluation at the end, the device), whose changes are appended to the history that
every process of the run reads, and how this launch is supervised and watched (invocation).
"""

from __future__ import annotations

from pathlib import Path

from fgrl import runconfig
from fgrl.cli import flag
from fgrl.files import FileRefused, load_torch_file
from fgrl.run.config import fields_of
from fgrl.scenarios import ScenarioError, expand

RECORDED = fields_of("run") + fields_of("resumable")
"""The LaunchConfig fields config.json records."""

MAY_CHANGE = fields_of("resumable") + fields_of("invocation")
"""What a resume may set anew."""


def _cycled(envs: str, agents: int) -> list[str]:
    try:
        names = expand(envs, trained=True)
    except ScenarioError:
        return []
    return [names[k % len(names)] for k in range(agents)]


def recorded_settings(record: dict, given: dict, run_dir: Path) -> tuple[dict, str]:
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
        elif name in MAY_CHANGE:
            same = True  # recorded in the history (resume_changes)
        else:
            same = given[name] == kept
        if not same:
            differ.append(f"{flag(name)} {kept!r} (given {given[name]!r})")
        settings[name] = given[name]
    if differ:
        return settings, f"{run_dir} was trained with {', '.join(differ)}: resume it with its own settings"
    return settings, ""


def resume_changes(record: dict, settings: dict) -> dict:
    """The resumable settings a resume gives anew (or that a record from before they were recorded
    lacks): appended to the run's history, where every process of the run reads them."""
    return {n: settings[n] for n in fields_of("resumable") if n in settings and record.get(n) != settings[n]}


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
