"""A run's recorded configuration, config.json in its run directory: written once by fgrl-launch
when the run is created, and read by every process of the run (each agent's TD3 and task
settings, the aggregator's task) and by a resume, so that no setting travels as a string."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from fgrl.cli import from_dict
from fgrl.rl.config import TD3Config
from fgrl.task.config import TaskConfig

FILE = "config.json"


def agent_name(k: int) -> str:
    """The name of a run's agent k (its robot's, its directory's)."""
    return f"agent{k}"


def roster(record: dict) -> list[str]:
    """The names of the run's agents."""
    return [agent_name(k) for k in range(int(record["agents"]))]


def run_dir_of(config: Path) -> Path:
    """The run directory of a run's config.json."""
    return Path(config).resolve().parent


class RunConfigError(ValueError):
    """A config.json that is not a run's configuration."""


def agent_seed(record: dict, k: int) -> int:
    """Agent k's seed, which is also its training layout stream's seed."""
    return int(record["seed"]) + 1000 * k


def training_layouts(record: dict) -> dict:
    """What a run's models trained on, as their files record it (fgrl-eval refuses to evaluate a
    model on those layouts unless told): the layout stream, its seeds and the scenarios."""
    return {"stream": "train", "seeds": [agent_seed(record, k) for k in range(int(record["agents"]))],
            "scenarios": sorted(set(record["envs"]))}  # fmt: skip


def read(path: Path) -> dict:
    """The JSON object of a run's config.json."""
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise RunConfigError(f"{path} is not a run configuration ({exc})") from None
    if not isinstance(record, dict):
        raise RunConfigError(f"{path} is not a run configuration (not an object)")
    return record


def learning(record: dict, *, source: Path | str = FILE) -> tuple[TD3Config, TaskConfig]:
    """The TD3 and task settings every agent of the run learns with. A record from before they
    were recorded this way ran with the defaults, and with its top-level rays_per_beam."""
    try:
        td3 = from_dict(TD3Config, record.get("td3", {}))
        task = from_dict(TaskConfig, record.get("task", {}), missing={"rays_per_beam": rays_per_beam(record)})
    except (ValueError, TypeError) as exc:
        raise RunConfigError(f"{source} is not a run configuration ({exc})") from None
    return td3, task


def rays_per_beam(record: dict) -> int:
    """The LiDAR model the run's simulator cast (runs from before the option existed had 1)."""
    task = record.get("task")
    return int(
        task["rays_per_beam"] if isinstance(task, dict) and "rays_per_beam" in task else record.get("rays_per_beam", 1)
    )


def read_learning(path: Path) -> tuple[TD3Config, TaskConfig]:
    """learning() of the config.json at path."""
    return learning(read(path), source=path)


HISTORY = "config-history.jsonl"
"""Beside config.json: one JSON object per line, each a change a resume made (a larger
--rounds), with its time; config.json itself is written once, when the run is created."""


def read_run(run_dir: Path) -> dict:
    """A run's configuration as it stands: config.json with every change of its history applied."""
    record = read(Path(run_dir) / FILE)
    history = Path(run_dir) / HISTORY
    if history.exists():
        for n, line in enumerate(history.read_text().splitlines(), 1):
            try:
                change = json.loads(line)
            except ValueError:  # a line cut short by a crash while it was appended: the change never happened
                if n == len(history.read_text().splitlines()):
                    break
                raise RunConfigError(f"{history}:{n} is not a JSON object") from None
            record |= {k: v for k, v in change.items() if k != "time"}
    return record


def append_change(run_dir: Path, change: dict) -> None:
    """Records a resume's change of the run's settings as a new line of its history."""
    line = json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **change})
    with (Path(run_dir) / HISTORY).open("a") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())
