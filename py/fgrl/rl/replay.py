"""The replay buffer, kept in memory-mapped files of the run directory.

Writes go to disk-backed pages as they happen, so a checkpoint need not copy
the buffer: it records how many transitions are valid, and a resumed agent
reopens the files. A killed agent loses at most the episode in flight.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from fgrl.files import CheckpointError

FIELDS = ("obs", "action", "reward", "next_obs", "discount")
# `reward` is the (n-step) discounted sum of the rewards up to next_obs; `discount` is
# what multiplies the value of next_obs in the target: gamma^n, or 0 after a terminal state.
CONTINUES = "continues"
# 1 where a row continues the episode of the row before it in the ring, 0 where it starts one (or
# follows another robot's row). Zero is the safe reading: a buffer written before the field
# existed opens with it all zeros, so its rows come out as sequences of one.
RESERVE_ROWS = 4096
# The files are sparse; the disk blocks for the next RESERVE_ROWS rows are claimed before
# they are written, because a write into a memory map on a full disk is a SIGBUS that kills
# the agent, where a failed claim is an error that leaves the last checkpoint standing.


class ReplayBuffer:
    def __init__(
        self, capacity: int, obs_dim: int, act_dim: int, *, directory: Path | None = None, seed: int = 0
    ) -> None:
        self.capacity, self.size, self.next = int(capacity), 0, 0
        shapes = {
            "obs": (obs_dim,),
            "action": (act_dim,),
            "reward": (1,),
            "next_obs": (obs_dim,),
            "discount": (1,),
            CONTINUES: (1,),
        }
        self.data: dict[str, np.ndarray] = {}
        self.paths: dict[str, Path] = {}
        self._reserved_to = 0  # rows below this have their disk blocks
        for name, shape in shapes.items():
            full = (self.capacity, *shape)
            if directory is None:
                self.data[name] = np.zeros(full, dtype=np.float32)
            else:
                directory.mkdir(parents=True, exist_ok=True)
                path = directory / f"{name}.f32"
                mode = "r+" if path.exists() and path.stat().st_size == 4 * np.prod(full) else "w+"
                self.data[name] = np.memmap(path, dtype=np.float32, mode=mode, shape=full)
                self.paths[name] = path
        self.rng = np.random.default_rng(seed)

    def _reserve(self, row: int) -> None:
        end = min(self.capacity, row + RESERVE_ROWS)
        if self.paths and hasattr(os, "posix_fallocate"):
            for name, path in self.paths.items():
                width = 4 * int(np.prod(self.data[name].shape[1:]))
                try:
                    fd = os.open(path, os.O_RDWR)
                    try:
                        os.posix_fallocate(fd, row * width, (end - row) * width)
                    finally:
                        os.close(fd)
                except OSError as exc:
                    raise CheckpointError(
                        f"cannot extend the replay buffer {path}: {exc.strerror or exc} (the last checkpoint is intact)"
                    ) from exc
        self._reserved_to = end

    def add(self, obs, action, reward: float, next_obs, discount: float, *, after: int | None = None) -> int:
        """Writes one transition and returns its row. `after` is the row of the transition before it
        in the same episode (what the last add for that robot returned), None at an episode's start:
        sample_sequences joins the two only if they lie next to each other in the ring."""
        i = self.next
        if i >= self._reserved_to or i < self._reserved_to - RESERVE_ROWS:
            self._reserve(i)
        d = self.data
        d["obs"][i] = obs
        d["action"][i] = action
        d["reward"][i, 0] = reward
        d["next_obs"][i] = next_obs
        d["discount"][i, 0] = discount
        d[CONTINUES][i, 0] = after is not None and after == (i - 1) % self.capacity
        self.next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return i

    def sample(self, batch: int, device: torch.device) -> tuple[torch.Tensor, ...]:
        idx = np.sort(self.rng.integers(0, self.size, size=batch))  # sorted: kinder to the page cache
        return tuple(torch.from_numpy(self.data[name][idx]).to(device) for name in FIELDS)

    def sample_sequences(
        self, batch: int, length: int, device: torch.device
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor]:
        """`batch` windows of `length` consecutive transitions for a policy with state (a recurrent
        TD3's sequence replay): the FIELDS, each (batch, length, width), and a mask (batch, length)
        that is 1 while the window stays in the episode it started in. A window starts at any row
        (a consumer that needs the state before it burns in on the window's head, as R2D2 does); it
        is cut at the episode's end and where the ring's newest row meets its oldest, and the rows
        cut off are zeros, so nothing of another episode leaks in."""
        if length < 1 or batch < 1:
            raise ValueError(f"sample_sequences needs batch >= 1 and length >= 1, not {batch} and {length}")
        if self.size == 0:
            raise ValueError("sample_sequences: the replay buffer is empty")
        start = self.rng.integers(0, self.size, size=batch)
        rows = (start[:, None] + np.arange(length)) % self.capacity
        joined = self.data[CONTINUES][rows, 0] > 0.5
        joined[:, 0] = True  # a window's first row is in its own episode by definition
        joined &= (rows != self.next) | (np.arange(length) == 0)  # the ring's oldest row follows its newest
        mask = np.logical_and.accumulate(joined, axis=1)
        fields = []
        for name in FIELDS:
            values = self.data[name][rows.ravel()].reshape(batch, length, -1) * mask[..., None]
            fields.append(torch.from_numpy(values.astype(np.float32, copy=False)).to(device))
        return tuple(fields), torch.from_numpy(mask.astype(np.float32)).to(device)

    def flush(self) -> None:
        for a in self.data.values():
            if isinstance(a, np.memmap):
                a.flush()

    def state_dict(self) -> dict:
        return {"size": self.size, "next": self.next, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.size, self.next = int(state["size"]), int(state["next"])
        self.rng.bit_generator.state = state["rng"]
