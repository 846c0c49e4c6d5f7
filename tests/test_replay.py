import numpy as np
import pytest

from ktrl.replay import ReplayMemory


def _frame(value: int) -> np.ndarray:
    return np.full((84, 84), value % 251, np.uint8)


def _fill(memory: ReplayMemory, episodes: list[int]) -> dict[int, tuple]:
    """Play synthetic games of the given lengths; the action is the transition's id, so that the
    true (obs, next_obs, terminated) of every sampled transition can be looked up."""
    truth, counter, tid = {}, 0, 0
    for length in episodes:
        stack = np.stack([_frame(counter + k) for k in range(4)])
        counter += 4
        memory.start_game(stack)
        for t in range(length):
            nxt = np.concatenate([stack[1:], _frame(counter)[None]])
            counter += 1
            terminated = t == length - 1
            memory.add(tid, float(tid), nxt, terminated)
            truth[tid] = (stack, nxt, terminated)
            stack, tid = nxt, tid + 1
    return truth


def test_samples_rebuild_the_true_stacks_across_games():
    memory = ReplayMemory(capacity=50)
    truth = _fill(memory, [7, 1, 12, 5])
    batch = memory.sample(64, np.random.default_rng(0))
    for obs, action, reward, nxt, term in zip(*batch, strict=True):
        true_obs, true_next, true_term = truth[int(action)]
        np.testing.assert_array_equal(obs, true_obs)
        np.testing.assert_array_equal(nxt, true_next)
        assert term == true_term and reward == float(action)


def test_ring_wraps_and_never_samples_overwritten_frames():
    memory = ReplayMemory(capacity=40)
    truth = _fill(memory, [3] * 60 + [25, 9])  # many short games: 4 frames each at their start
    assert memory.size == 40
    batch = memory.sample(500, np.random.default_rng(1))
    newest = max(truth)
    assert batch.action.min() > newest - 40  # only the last 40 transitions
    for obs, action, nxt in zip(batch.obs, batch.action, batch.next_obs, strict=True):
        np.testing.assert_array_equal(obs, truth[int(action)][0])
        np.testing.assert_array_equal(nxt, truth[int(action)][1])


def test_stores_each_frame_once():
    memory = ReplayMemory(capacity=10_000)
    assert memory.frames.nbytes < 1.2 * 10_000 * 84 * 84  # not 4 (or 8) copies per transition


def test_sampling_empty_memory_is_an_error():
    with pytest.raises(RuntimeError):
        ReplayMemory(10).sample(1, np.random.default_rng(0))
