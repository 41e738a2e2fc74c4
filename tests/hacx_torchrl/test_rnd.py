from __future__ import annotations

import doctest
import io
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

import hacx_torchrl.rnd as rnd_module
from hacx_torchrl.rnd import RNDCurriculum

HALF = 25.0  # a 50 m x 50 m square
BOUNDS = {"input_low": [-HALF, -HALF], "input_high": [HALF, HALF]}


def make_rnd(**kwargs) -> RNDCurriculum:
    kwargs = {**BOUNDS, "seed": 0, **kwargs}
    return RNDCurriculum(**kwargs)


def disc(radius: float, n: int, seed: int, center=(0.0, 0.0)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    angle = torch.rand(n, generator=g) * 2 * math.pi
    r = radius * torch.rand(n, generator=g).sqrt()
    return torch.stack([r * angle.cos(), r * angle.sin()], -1) + torch.tensor(center)


def ring(radius: float, n: int = 256, center=(0.0, 0.0)) -> torch.Tensor:
    angle = torch.linspace(0, 2 * math.pi, n + 1)[:-1]
    return torch.stack([radius * angle.cos(), radius * angle.sin()], -1) + torch.tensor(center)


def grid(n: int = 64) -> torch.Tensor:
    axis = torch.linspace(-HALF, HALF, n)
    return torch.cartesian_prod(axis, axis)


class PointEnv(EnvBase):
    """A point that moves by its action on the square; observes its own (x, y) as "achieved_goal"."""

    def __init__(self):
        super().__init__()
        self.observation_spec = Composite(achieved_goal=Unbounded(shape=(2,)))
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(2,))
        self.reward_spec = Unbounded(shape=(1,))

    def _reset(self, tensordict=None, **kwargs):
        return TensorDict({"achieved_goal": torch.zeros(2)}, [])

    def _step(self, tensordict):
        pos = tensordict["achieved_goal"] + tensordict["action"]
        return TensorDict(
            {
                "achieved_goal": pos,
                "reward": torch.zeros(1),
                "done": torch.zeros(1, dtype=torch.bool),
                "terminated": torch.zeros(1, dtype=torch.bool),
            },
            [],
        )

    def _set_seed(self, seed):
        return seed


def walk_east(td):
    # Walks along +x at 0.5 m/step: from the visited origin into unvisited ground.
    td["action"] = torch.tensor([0.5, 0.0])
    return td


def test_docstring_example_runs():
    result = doctest.testmod(rnd_module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0


def test_everything_is_new_at_init():
    rnd = make_rnd()
    nov = rnd.novelty(grid())
    assert nov.shape == (64 * 64,)
    assert bool(rnd.is_new(grid()).all())
    assert nov.min() > 4 * rnd.epsilon


def test_update_makes_visited_region_old_and_keeps_far_region_new():
    rnd = make_rnd()
    rnd.record(disc(3.0, 5000, seed=1))
    inside, far = disc(2.5, 2000, seed=2), torch.cat([ring(8.0), ring(15.0), ring(6.0, center=(15.0, -15.0))])
    before_inside = rnd.novelty(inside).mean()
    metrics = rnd.update()
    assert rnd.phase == 1
    assert metrics["loss_after"] < 0.01 * metrics["loss_before"]
    assert metrics["frac_new_before"] == 1.0 and metrics["frac_new_after"] < 0.01
    assert rnd.novelty(inside).mean() < 0.1 * before_inside
    assert rnd.is_new(inside).float().mean() < 0.01
    assert bool(rnd.is_new(far).all())
    assert bool(rnd.is_new(ring(5.0)).all())  # 2 m outside the visited disc


def test_reward_values_and_shape():
    rnd = make_rnd(update_steps=200)
    rnd.record(disc(3.0, 3000, seed=1))
    rnd.update()
    x = torch.cat([disc(2.0, 100, seed=3), ring(10.0, 100)]).reshape(4, 50, 2)
    r = rnd.reward(x)
    assert r.shape == (4, 50, 1) and r.dtype == torch.float32
    assert set(r.unique().tolist()) == {0.0, -1.0}
    torch.testing.assert_close(r, rnd.is_new(x).float().unsqueeze(-1) - 1, rtol=0, atol=0)


def test_reward_is_constant_within_a_phase():
    rnd = make_rnd(phase_episodes=3, update_steps=100)
    probe = grid(16)
    nov0 = rnd.novelty(probe)
    params0 = [p.clone() for p in rnd.predictor.parameters()]
    for _ in range(2):
        rnd.record(disc(3.0, 500, seed=rnd.episodes))
        assert rnd.end_episode() is False
        torch.testing.assert_close(rnd.novelty(probe), nov0, rtol=0, atol=0)
    assert rnd.phase == 0 and rnd.episodes == 2
    assert all(torch.equal(p, q) for p, q in zip(params0, rnd.predictor.parameters()))
    assert rnd.end_episode() is True
    assert rnd.phase == 1 and rnd.episodes == 3
    assert not torch.equal(rnd.novelty(probe), nov0)
    assert rnd.last_metrics["phase"] == 1.0
    # Several episodes at once (batched envs) crossing one phase boundary: one update.
    assert rnd.end_episode(num_episodes=2) is False
    assert rnd.end_episode(num_episodes=2) is True and rnd.phase == 2 and rnd.episodes == 7


def test_phase_end_with_empty_store_is_skipped():
    rnd = make_rnd(phase_episodes=1)
    with pytest.warns(UserWarning, match="no visited states"):
        assert rnd.end_episode() is False
    assert rnd.phase == 0
    with pytest.raises(RuntimeError, match="empty"):
        rnd.update()


def test_env_path_and_replay_buffer_path_agree():
    rnd = make_rnd(update_steps=300)
    rnd.record(disc(3.0, 3000, seed=1))
    rnd.update()
    env = TransformedEnv(PointEnv(), rnd)
    check_env_specs(env)
    assert "exploration_reward" in env.reward_keys
    data = env.rollout(20, policy=walk_east)
    env_reward = data["next", "exploration_reward"]
    assert env_reward.shape == (20, 1)
    # The walk leaves the visited disc: both rewards appear.
    assert set(env_reward.unique().tolist()) == {0.0, -1.0}
    torch.testing.assert_close(env_reward, rnd.reward(data["next", "achieved_goal"]), rtol=0, atol=0)

    # forward() on the same transitions, reward removed first.
    offline = data.clone().exclude(("next", "exploration_reward"))
    torch.testing.assert_close(rnd(offline)["next", "exploration_reward"], env_reward, rtol=0, atol=0)

    # Through a replay buffer: samples carry the reward of the phase they are sampled in.
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), transform=rnd.forward, batch_size=20)
    rb.extend(data.exclude(("next", "exploration_reward")))
    sample = rb.sample()
    torch.testing.assert_close(
        sample["next", "exploration_reward"], rnd.reward(sample["next", "achieved_goal"]), rtol=0, atol=0
    )
    rnd.record(data["next", "achieved_goal"])
    rnd.update()
    sample = rb.sample()
    assert bool((sample["next", "exploration_reward"] == -1).all())  # the walked path is now old


def test_record_on_step_records_env_steps():
    rnd = make_rnd(record_on_step=True)
    env = TransformedEnv(PointEnv(), rnd)
    env.rollout(5, policy=walk_east)
    assert rnd.num_visited == 5
    torch.testing.assert_close(rnd.visited[:, 0], torch.arange(1, 6) * 0.5)
    rnd.record_on_step = False
    env.rollout(5, policy=walk_east)
    assert rnd.num_visited == 5


def test_reservoir_keeps_a_uniform_sample_at_capacity():
    rnd = make_rnd(visited_capacity=500)
    values = torch.arange(10_000, dtype=torch.float32)
    for chunk in values.split(137):
        rnd.record(torch.stack([chunk, -chunk], -1))
    assert rnd.num_visited == 500 and rnd.num_seen == 10_000
    kept = rnd.visited[:, 0]
    assert kept.unique().numel() == 500
    torch.testing.assert_close(rnd.visited[:, 1], -kept)
    # A uniform sample of 0..9999: mean near 5000 (std of the mean ~130), both halves present.
    assert abs(kept.mean().item() - 5000) < 600
    assert (kept < 2000).sum() > 50 and (kept >= 8000).sum() > 50


def test_state_dict_roundtrip_resumes_exactly():
    kwargs = {"phase_episodes": 2, "update_steps": 50}
    rnd = make_rnd(**kwargs)
    rnd.record(disc(3.0, 2000, seed=1))
    rnd.end_episode()
    rnd.end_episode()
    rnd.record(disc(6.0, 2000, seed=2))
    rnd.end_episode()
    buffer = io.BytesIO()
    torch.save(rnd.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=False)

    resumed = make_rnd(**kwargs, seed=123)  # different random nets, overwritten by the load
    resumed.load_state_dict(state)
    probe = grid(32)
    torch.testing.assert_close(resumed.novelty(probe), rnd.novelty(probe), rtol=0, atol=0)
    assert (resumed.phase, resumed.episodes, resumed.num_visited, resumed.num_seen) == (1, 3, 4000, 4000)
    torch.testing.assert_close(resumed.visited, rnd.visited, rtol=0, atol=0)
    # Generator and Adam state came along: the next phase is identical too.
    extra = disc(8.0, 500, seed=3)
    for t in (rnd, resumed):
        t.record(extra)
        assert t.end_episode() is True
    torch.testing.assert_close(resumed.novelty(probe), rnd.novelty(probe), rtol=0, atol=0)
    torch.testing.assert_close(resumed.visited, rnd.visited, rtol=0, atol=0)


def test_curriculum_shrinks_new_region_as_the_visited_disc_grows():
    rnd = make_rnd(phase_episodes=2)
    probe = grid(48)
    fractions = [rnd.is_new(probe).float().mean().item()]
    for phase, radius in enumerate((4.0, 8.0, 13.0, 19.0, 26.0)):
        # Two episodes per phase, each visiting the current disc.
        for episode in range(2):
            rnd.record(disc(radius, 2000, seed=10 * phase + episode))
            rnd.end_episode()
        assert rnd.phase == phase + 1
        fractions.append(rnd.is_new(probe).float().mean().item())
        inside = disc(0.8 * radius, 500, seed=99)
        assert rnd.is_new(inside).float().mean() < 0.05
    assert fractions[0] == 1.0
    assert all(b < a for a, b in zip(fractions, fractions[1:])), fractions
    assert fractions[-1] < 0.25, fractions


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"epsilon": 0.0}, "epsilon must be a finite number > 0"),
        ({"epsilon": -1.0}, "epsilon"),
        ({"phase_episodes": 0}, "phase_episodes must be an int >= 1"),
        ({"update_steps": 0}, "update_steps"),
        ({"batch_size": 0}, "batch_size"),
        ({"lr": 0.0}, "lr"),
        ({"visited_capacity": 0}, "visited_capacity"),
        ({"code_dim": 0}, "code_dim"),
        ({"hidden": (64, 0)}, "hidden"),
        ({"fourier_scale": float("nan")}, "fourier_scale"),
        ({"input_low": [0.0, 5.0], "input_high": [1.0, 5.0]}, "input_low must be < input_high"),
        ({"input_low": [0.0], "input_high": [1.0, 1.0]}, "one shape"),
        ({"in_keys": [("next", "a"), ("next", "b")]}, "exactly one key"),
        ({"seed": 1.5}, "seed"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_rnd(**kwargs)


def test_bad_points_raise():
    rnd = make_rnd()
    with pytest.raises(ValueError, match=r"shape \[\.\.\., 2\]"):
        rnd.novelty(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="non-finite"):
        rnd.record(torch.tensor([[0.0, float("nan")]]))
    with pytest.raises(ValueError, match="num_episodes"):
        rnd.end_episode(num_episodes=-1)


def test_env_with_wrong_goal_dim_is_rejected():
    rnd = RNDCurriculum(input_low=[0.0, 0.0, 0.0], input_high=[1.0, 1.0, 1.0], seed=0)
    env = TransformedEnv(PointEnv(), rnd)
    with pytest.raises(ValueError, match="achieved_goal"):
        env.rollout(2)


if __name__ == "__main__":
    args, unknown = __import__("argparse").ArgumentParser().parse_known_args()
    pytest.main([__file__, "--capture", "no", "--exitfirst"] + unknown)
