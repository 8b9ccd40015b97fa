"""n-step returns (TD3Config.n_step): a robot's decisions wait until n are pending, then the oldest
enters the replay with the discounted sum of the rewards after it and the discount to bootstrap
with; at an episode's end all pending ones enter. Any loop that trains with TD3 stores through one
of these per robot."""

from __future__ import annotations

from fgrl.rl.replay import ReplayBuffer


class NStepReturns:
    """One robot's pending decisions, each (obs, action, its discounted scaled reward, the discount
    over its scans)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.pending: list[tuple] = []
        self.last_row: int | None = None  # where this robot's episode last entered the buffer

    def add(self, obs, action, reward: float, discount: float) -> None:
        self.pending.append((obs, action, reward, discount))

    def store(self, buffer: ReplayBuffer, next_obs, *, terminal: bool, flush: bool) -> None:
        """Moves the transitions that are due into `buffer`: the oldest once n are pending, or all of them
        with flush (the episode ended: terminal, or cut by its time limit, which still bootstraps)."""
        while self.pending and (flush or len(self.pending) >= self.n):
            ret, discount = 0.0, 1.0
            for _, _, r, g in self.pending:
                ret += discount * r
                discount *= g
            if terminal:
                discount = 0.0
            obs, action, _, _ = self.pending.pop(0)
            self.last_row = buffer.add(obs, action, ret, next_obs, discount, after=self.last_row)
            if not flush:
                break
        if flush:  # the next decision starts another episode
            self.last_row = None
