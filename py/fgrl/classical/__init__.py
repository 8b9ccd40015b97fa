"""Classical controllers on the policies' own sensor, as baselines beside every learned model.

`classical:dwa` (fgrl.classical.dwa) and `classical:tangent-bug` (fgrl.classical.tangent_bug)
are models like any other: fgrl-eval, fgrl-drive, fgrl-field-trial and the experiments take
them where they take a policy file (fgrl.rl.policy.load_policy), and they decide through the
same loops, at the same decision period, from the same observation (fgrl.task.episode.Percept:
the 28-number frame and the odometry pose), within the robot's limits (TaskConfig's v_max, w_max).
"""

from __future__ import annotations

import numpy as np

from fgrl.classical.dwa import DWA
from fgrl.classical.scan import read_scan
from fgrl.classical.tangent_bug import TangentBug
from fgrl.task.config import TaskConfig

PREFIX = "classical:"
CONTROLLERS = {"dwa": DWA, "tangent-bug": TangentBug}


class ClassicalError(ValueError):
    """A classical:NAME that names no controller."""


class Classical:
    """A controller with the interface of a policy (fgrl.rl.policy.Policy): begin() a new episode's
    state, decide(percepts, states) an action in [-1, 1]^2 for each robot."""

    def __init__(self, controller) -> None:
        self.controller, self.task = controller, controller.task
        self.meta = {"classical": controller.name}

    def begin(self):
        return self.controller.begin()

    def decide(self, percepts, states) -> np.ndarray:
        actions = np.empty((len(percepts), 2), dtype=np.float32)
        for k, (percept, state) in enumerate(zip(percepts, states, strict=True)):
            scan = read_scan(percept.obs, self.task)
            if state is None:
                v, w = self.controller.velocity(scan)
            else:
                v, w = self.controller.velocity(scan, state, percept.pose)
            actions[k] = (2.0 * v / self.task.v_max - 1.0, w / self.task.w_max)
        return np.clip(actions, -1.0, 1.0)


def is_classical(name) -> bool:
    return str(name).startswith(PREFIX)


def load_classical(name: str, task: TaskConfig | None = None) -> Classical:
    """classical:dwa or classical:tangent-bug, on the task's sensor and limits (default: the paper's)."""
    which = str(name).removeprefix(PREFIX)
    if which not in CONTROLLERS:
        raise ClassicalError(f"{name}: no such controller (there are {', '.join(PREFIX + n for n in CONTROLLERS)})")
    return Classical(CONTROLLERS[which](task or TaskConfig()))
