"""A trained policy as one torch file: the actor's weights and the spec it was trained with.

Loadable for evaluation and on a real robot without anything of the training (no critics, no
optimiser, no replay buffer); load_torch_policy reads a Stable-Baselines3 model file too
(fgrl.rl.sb3). fgrl.rl.policy.load_policy is the one door to every kind of policy; export_onnx
writes the file a robot without torch runs (fgrl.rl.onnx_policy).
"""

from __future__ import annotations

import json
import logging
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from fgrl.files import FileRefused, atomic_torch_save, atomic_write_bytes, load_torch_file
from fgrl.navigator import PLANNER_KEY
from fgrl.navigator.config import PlannerConfig
from fgrl.rl.networks import Actor
from fgrl.rl.onnx_policy import INPUT, METADATA_KEY, OUTPUT, header, load_onnx_policy
from fgrl.rl.policy_format import FORMAT, PolicyError, task_from_dict
from fgrl.rl.sb3 import SB3Error, actor_from_sb3, is_sb3_model
from fgrl.task.config import TaskConfig


class Policy:
    """obs (28 numbers, see fgrl.task.observation) -> action in [-1, 1]^2, greedy.

    Every loop that drives a robot (fgrl.evaluation.runner, fgrl-drive) decides through
    begin() at an episode's start and decide(percepts, states) at each decision, the interface a
    policy with a memory needs (fgrl.classical's controllers have it too); this one has none."""

    def __init__(self, actor: Actor, task: TaskConfig, meta: dict) -> None:
        self.actor, self.task, self.meta = actor.eval(), task, meta

    def begin(self) -> None:
        """A new episode's state: none, the actor is memoryless."""
        return None

    def decide(self, percepts, states) -> np.ndarray:
        """One action per robot (percepts: fgrl.task.episode.Percept; states: each one's begin())."""
        return np.atleast_2d(self.act(np.stack([p.obs for p in percepts])))

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        single = x.ndim == 1
        out = self.actor(x.unsqueeze(0) if single else x)
        return (out[0] if single else out).numpy()


def hidden_sizes(actor: Actor) -> tuple[int, ...]:
    """The sizes of the actor's hidden layers (what save_policy records)."""
    return tuple(m.out_features for m in actor.net if isinstance(m, torch.nn.Linear))[:-1]


def save_policy(
    path: Path, actor: Actor, task: TaskConfig, hidden: tuple[int, ...], *, keep_earlier: str = "", **meta
) -> None:
    """Writes the policy file (one trained along the navigator's way, TaskConfig.waypoints, with the
    planner's settings: it loads as the navigator). With keep_earlier, a meta key: a file already at `path` whose value
    of that key differs (a finished run trained on: more episodes, more rounds) is kept as
    <stem>-<key><its value>.pt first, so a run extended by --resume loses none of its models."""
    if keep_earlier:
        _set_aside(Path(path), keep_earlier, meta.get(keep_earlier))
    if task.waypoints and PLANNER_KEY not in meta:  # trained along the way: it drives along it
        meta[PLANNER_KEY] = PlannerConfig().to_dict()
    described = header(task, hidden, meta)
    weights = {k: v.detach().cpu() for k, v in actor.state_dict().items()}
    atomic_torch_save({"format": described.pop("format"), "actor": weights, **described}, Path(path))


def save_navigator(path: Path, policy: Policy, config, **meta) -> None:
    """Writes `policy` with the navigator's planner settings (fgrl.navigator.config.PlannerConfig)
    in its metadata: a file that loads as the navigator over it (fgrl.rl.policy.load_policy)."""
    save_policy(path, policy.actor, policy.task, hidden_sizes(policy.actor),
                **{**policy.meta, PLANNER_KEY: config.to_dict(), **meta})  # fmt: skip


def _set_aside(path: Path, key: str, value) -> None:
    if not path.is_file():
        return
    try:
        earlier = load_torch_policy(path).meta.get(key)
    except PolicyError:  # not a policy file of ours: written over, as a path given for output is
        return
    if earlier is None or earlier == value:
        return
    kept, n = path.with_name(f"{path.stem}-{key}{earlier}{path.suffix}"), 1
    while kept.exists():  # a name already taken is not written over either
        n += 1
        kept = path.with_name(f"{path.stem}-{key}{earlier}-{n}{path.suffix}")
    path.replace(kept)


def load_torch_policy(path: Path) -> Policy:
    """A policy file of ours, an agent's checkpoint.pt or a Stable-Baselines3 model file
    (fgrl.rl.policy.load_policy says which is which)."""
    if is_sb3_model(path):
        try:
            return Policy(*actor_from_sb3(path))
        except SB3Error as exc:
            raise PolicyError(str(exc)) from None
    try:  # policy files and checkpoints travel (to robots, between people): read without running code
        blob = load_torch_file(path, "a policy file or an agent's checkpoint")
    except FileRefused as exc:
        raise PolicyError(str(exc)) from None
    try:
        return _from_blob(path, blob)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, PolicyError):
            raise
        raise PolicyError(f"{path}: not a policy file of this project (its fields do not fit: {exc!r})") from None


def _from_blob(path: Path, blob) -> Policy:
    if isinstance(blob, dict) and "td3" in blob and "config" in blob:  # an agent's training checkpoint
        return _from_checkpoint(path, blob)
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise PolicyError(
            f"{path}: not a policy file (format {blob.get('format') if isinstance(blob, dict) else None!r})"
        )
    task = task_from_dict(blob["task"])
    if blob.get("heading_index") is not None:
        raise PolicyError(
            f"{path}: its networks take the goal's heading as a sine and cosine (a variant that was not kept); "
            "this version cannot run it"
        )
    actor = Actor(int(blob["observation_size"]), int(blob["action_size"]), tuple(blob["hidden"]))
    try:
        actor.load_state_dict(blob["actor"])
    except RuntimeError as exc:
        raise PolicyError(f"{path}: weights do not fit the network they declare ({exc})") from None
    return Policy(actor, task, dict(blob.get("meta", {})))


def _from_checkpoint(path: Path, blob: dict) -> Policy:
    """The actor of a training checkpoint (fgrl-agent's checkpoint.pt), to evaluate a run in flight."""
    config = blob["config"]
    task = task_from_dict(config["task"])
    if config["td3"].get("heading_features"):
        raise PolicyError(f"{path}: trained with heading features (a variant that was not kept); this version cannot")
    actor = Actor(task.observation_size, 2, tuple(config["td3"]["hidden"]))
    try:
        actor.load_state_dict(blob["td3"]["actor"])
    except RuntimeError as exc:
        raise PolicyError(f"{path}: the checkpoint's actor does not fit its configuration ({exc})") from None
    return Policy(actor, task, {"checkpoint": str(path), "episode": blob.get("episode")})


CHECK_OBSERVATIONS = 1000
"""Observations an export is checked on: uniform over each input's range (ranges, goal distance
and v in [0, 1], heading and w in [-1, 1])."""
TOLERANCE = 1e-5
"""The largest difference between an ONNX action and the torch one that an export may have."""


def probe_observations(task: TaskConfig, n: int = CHECK_OBSERVATIONS, seed: int = 0) -> np.ndarray:
    """n observations spread over the input's range (see CHECK_OBSERVATIONS)."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1.0, 1.0, (n, task.history, task.frame_size)).astype(np.float32)
    frame = task.frame
    for nonnegative in (frame.ranges, frame.distance, frame.v):
        obs[:, :, nonnegative] = np.abs(obs[:, :, nonnegative])
    memory = rng.uniform(0.0, 1.0, (n, task.memory_size)).astype(np.float32)
    return np.concatenate([obs.reshape(n, task.history * task.frame_size), memory], axis=1)


def export_onnx(policy: Policy, out: Path) -> float:
    """Writes `policy` (its actor, and its header as metadata) to the ONNX file `out` with torch's
    exporter (torch.export; it needs onnxscript), and returns the largest |ONNX action - torch
    action| over probe_observations. The file is replaced only when that is within TOLERANCE
    (PolicyError otherwise); fgrl.rl.onnx_policy runs it."""
    out = Path(out)
    actor = policy.actor.eval()
    example = torch.zeros(1, policy.task.observation_size)
    quiet = logging.getLogger("torch.onnx")  # its notes on optional packages (torchvision) are not ours
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            actor, (example,), dynamo=True, input_names=[INPUT], output_names=[OUTPUT], verbose=False,
            dynamic_shapes={"obs": {0: torch.export.Dim("batch")}},
        )  # fmt: skip
    quiet.setLevel(level)
    model = program.model_proto
    hidden = hidden_sizes(actor)
    entry = model.metadata_props.add()
    entry.key = METADATA_KEY
    entry.value = json.dumps(header(policy.task, hidden, policy.meta), sort_keys=True, default=str)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as scratch:
        trial = Path(scratch) / out.name
        atomic_write_bytes(trial, model.SerializeToString())
        observations = probe_observations(policy.task)
        error = float(np.abs(load_onnx_policy(trial).act(observations) - policy.act(observations)).max())
        if not error <= TOLERANCE:
            raise PolicyError(f"{out}: the export's actions differ from torch's by {error:.2e} (> {TOLERANCE:g})")
        trial.chmod(0o644)  # a model file is for others to read (the atomic write made it private)
        trial.replace(out)
    return error
