"""The replay's sequences (ReplayBuffer.sample_sequences): windows of one episode, cut where it ends,
where the ring's newest row meets its oldest, and between robots that share a buffer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fgrl.rl.nstep import NStepReturns
from fgrl.rl.replay import ReplayBuffer

CPU = torch.device("cpu")


def write_episode(buffer: ReplayBuffer, returns: NStepReturns, episode: int, steps: int) -> None:
    """An episode whose observations say (episode, step) in their first two entries."""
    for t in range(steps):
        obs = np.array([episode, t, 1.0], dtype=np.float32)
        returns.add(obs, np.zeros(2, np.float32), 1.0, 0.9)
        last = t == steps - 1
        returns.store(buffer, obs + [0, 1, 0], terminal=last, flush=last)


def windows(buffer: ReplayBuffer, length: int, batch: int = 400):
    (obs, *_rest), mask = buffer.sample_sequences(batch, length, CPU)
    assert obs.shape == (batch, length, 3) and mask.shape == (batch, length)
    return obs.numpy(), mask.numpy()


def assert_one_episode_each(obs: np.ndarray, mask: np.ndarray) -> None:
    """Every window: its valid rows are consecutive steps of the episode its first row is in, and
    the rows cut off are zeros."""
    assert np.all(mask[:, 0] == 1)
    for w, m in zip(obs, mask, strict=True):
        n = int(m.sum())
        assert np.all(m[:n] == 1) and np.all(m[n:] == 0)  # cut once, never joined again
        assert np.all(w[:n, 0] == w[0, 0]) and np.all(np.diff(w[:n, 1]) == 1)
        assert np.all(w[n:] == 0)


@pytest.mark.parametrize("n_step", [1, 3])
def test_windows_stay_in_their_episode_and_reach_its_end(n_step):
    buffer, returns = ReplayBuffer(200, 3, 2, seed=0), NStepReturns(n_step)
    lengths = [5, 1, 12, 7]
    for e, steps in enumerate(lengths):
        write_episode(buffer, returns, e, steps)
    obs, mask = windows(buffer, 6)
    assert_one_episode_each(obs, mask)
    # a window is cut exactly at its episode's end, or runs its full length
    ends = {e: steps - 1 for e, steps in enumerate(lengths)}
    for w, m in zip(obs, mask, strict=True):
        n = int(m.sum())
        assert n == 6 or w[n - 1, 1] == ends[int(w[0, 0])]
    assert mask.sum(axis=1).max() == 6  # the 12-step episode gives whole windows


def test_the_ring_cuts_where_its_newest_row_meets_its_oldest():
    buffer, returns = ReplayBuffer(10, 3, 2, seed=1), NStepReturns(1)
    write_episode(buffer, returns, 0, 25)  # one long episode: rows 0-9 now hold steps 20-24, 15-19
    obs, mask = windows(buffer, 8)
    assert_one_episode_each(obs, mask)
    assert np.all(obs[:, :, 1][mask == 1] >= 15)  # nothing overwritten comes back


def test_robots_writing_in_turn_give_sequences_of_one():
    buffer = ReplayBuffer(50, 3, 2, seed=2)
    robots = [NStepReturns(1), NStepReturns(1)]
    for t in range(10):
        for k, returns in enumerate(robots):
            obs = np.array([k, t, 1.0], dtype=np.float32)
            returns.add(obs, np.zeros(2, np.float32), 0.0, 0.9)
            returns.store(buffer, obs, terminal=False, flush=False)
    _, mask = windows(buffer, 4)
    assert np.all(mask[:, 0] == 1) and np.all(mask[:, 1:] == 0)


def test_sequences_survive_a_reopen_and_an_old_buffer_gives_sequences_of_one(tmp_path):
    buffer, returns = ReplayBuffer(100, 3, 2, directory=tmp_path, seed=3), NStepReturns(2)
    write_episode(buffer, returns, 0, 30)
    buffer.flush()
    state = buffer.state_dict()
    reopened = ReplayBuffer(100, 3, 2, directory=tmp_path, seed=3)
    reopened.load_state_dict(state)
    obs, mask = windows(reopened, 5)
    assert_one_episode_each(obs, mask)
    assert mask.sum(axis=1).max() == 5
    (tmp_path / "continues.f32").unlink()  # a buffer written before the field existed
    old = ReplayBuffer(100, 3, 2, directory=tmp_path, seed=3)
    old.load_state_dict(state)
    _, mask = windows(old, 5)
    assert np.all(mask[:, 1:] == 0)


def test_bad_requests_are_refused():
    buffer = ReplayBuffer(10, 3, 2, seed=0)
    with pytest.raises(ValueError, match="empty"):
        buffer.sample_sequences(4, 3, CPU)
    write_episode(buffer, NStepReturns(1), 0, 3)
    with pytest.raises(ValueError, match="length >= 1"):
        buffer.sample_sequences(4, 0, CPU)
