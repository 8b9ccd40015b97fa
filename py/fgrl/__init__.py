"""FGRL: federated growing reinforcement learning for mapless robot navigation.

Importing fgrl registers the task with Gymnasium: `gymnasium.make("fgrl/Navigation-v0",
scenario="env1")` (fgrl.task.env.NavEnv, starting its own simulator) and
`gymnasium.make_vec("fgrl/Navigation-v0", num_envs=N)` (fgrl.task.vector.NavVectorEnv).
`gymnasium.make("fgrl:fgrl/Navigation-v0")` imports fgrl itself.
"""

__version__ = "0.1.0"

ENV_ID = "fgrl/Navigation-v0"
"""The Gymnasium id of the task, with the protocol's decision period and reward scale."""

try:  # a robot's computer runs the bridge without Gymnasium (make robot)
    from gymnasium.envs.registration import register, registry
except ImportError:  # pragma: no cover
    registry = None
if registry is not None and ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="fgrl.task.env:NavEnv",
        vector_entry_point="fgrl.task.vector:NavVectorEnv",
        kwargs={"start_simulator": True},
    )
