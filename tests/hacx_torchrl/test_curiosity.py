"""CHAC's intrinsic reward: normalised to [-1, 0], frozen bounds, eta mixing."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from hacx_torchrl import CuriosityReward


def batch(n=32, seed=0, reward=-1.0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randn(n, 3, generator=g), "action": torch.randn(n, 2, generator=g),
            "next": {"observation": torch.randn(n, 3, generator=g), "reward": torch.full((n, 1), reward)},
        },
        [n],
    )


def test_bonus_in_range_with_extremes():
    torch.manual_seed(0)
    cur = CuriosityReward(3, 2, err_list_size=10_000)
    b = cur.bonus(batch())
    assert ((b >= -1) & (b <= 0)).all()
    assert b.min().item() == pytest.approx(-1.0) and b.max().item() == pytest.approx(0.0)


def test_bounds_freeze_after_err_list_size():
    torch.manual_seed(0)
    cur = CuriosityReward(3, 2, err_list_size=32)
    cur.bonus(batch(seed=0))
    lo, hi = cur.err_min.clone(), cur.err_max.clone()
    cur.bonus(batch(seed=1) .apply(lambda x: x * 10))  # much larger errors, but the list is full
    assert cur.err_min == lo and cur.err_max == hi


def test_eta_mixing():
    torch.manual_seed(0)
    cur = CuriosityReward(3, 2, eta=0.5, err_list_size=10_000)
    b = batch(reward=-10.0)  # a subgoal-test penalty, say
    ref = CuriosityReward(3, 2, eta=0.5, err_list_size=10_000)
    ref.load_state_dict(cur.state_dict())
    bonus = ref.bonus(b.clone())
    cur.mix(b)
    torch.testing.assert_close(b["next", "reward"], 0.5 * -10.0 + 0.5 * bonus)


def test_update_reduces_error():
    torch.manual_seed(0)
    cur = CuriosityReward(3, 2, err_list_size=10)
    b = batch(n=64)
    first = cur.update(b)
    for _ in range(200):
        last = cur.update(b)
    assert last < 0.5 * first


def test_bad_eta():
    with pytest.raises(ValueError, match="eta"):
        CuriosityReward(3, 2, eta=2.0)
