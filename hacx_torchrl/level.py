"""One level of a hierarchy: a goal-conditioned actor/critic pair (HAC, DDPG-style)."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from hacx_torchrl import defaults as D

__all__ = ["GoalActor", "BoundedCritic", "Level"]


def _input_scale(module: nn.Module, in_features: int, input_scale) -> None:
    # A fixed divisor of the network's input (not trained, not saved: it comes from the
    # task's bounds); None keeps HAC's raw input.
    if input_scale is None:
        module.in_scale = None
        return
    scale = torch.as_tensor(np.asarray(input_scale, dtype=np.float32)).reshape(-1)
    if scale.numel() != in_features or not bool((scale > 0).all()):
        raise ValueError(f"{type(module).__name__}: input_scale needs {in_features} values > 0, got {scale.tolist()}")
    module.register_buffer("in_scale", scale, persistent=False)


def _projection(module: nn.Module, name: str, obs_dim: int, dim: int, projection) -> None:
    # A fixed linear map state -> goal space (P [obs_dim, dim], c [dim]) whose image is
    # subtracted from a goal-space input (goal_input="relative"); None keeps it absolute.
    if projection is None:
        setattr(module, name, None)
        setattr(module, name + "_offset", None)
        return
    mat, off = (torch.as_tensor(np.asarray(x, dtype=np.float32)) for x in projection)
    if mat.shape != (obs_dim, dim) or off.shape != (dim,):
        raise ValueError(f"{type(module).__name__}: {name} needs a [{obs_dim}, {dim}] matrix and a [{dim}] offset, "
                         f"got {tuple(mat.shape)} and {tuple(off.shape)}")
    module.register_buffer(name, mat, persistent=False)
    module.register_buffer(name + "_offset", off, persistent=False)


def _relative(x: torch.Tensor, obs: torch.Tensor, mat: torch.Tensor | None, off: torch.Tensor | None) -> torch.Tensor:
    return x if mat is None else x - (obs @ mat + off)


def action_box(observation: np.ndarray, low: np.ndarray, high: np.ndarray, action_range) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of a level's action at ``observation``: ``[low, high]``, or with ``action_range = (P, c, r)``
    the box ``s P + c +- r`` inside them (the centre clipped into ``[low, high]`` first)."""
    if action_range is None:
        return low, high
    mat, off, r = action_range
    centre = np.clip(observation @ mat + off, low, high)
    return np.maximum(low, centre - r), np.minimum(high, centre + r)


def _mlp(in_features: int, out_features: int, hidden: Sequence[int]) -> MLP:
    net = MLP(
        in_features=in_features,
        out_features=out_features,
        num_cells=list(hidden),
        activation_class=nn.ReLU,
    )
    # HAC: hidden layers U(+-1/sqrt(fan_in)) (torch's Linear default), output layer U(+-3e-3).
    last = [m for m in net.modules() if isinstance(m, nn.Linear)][-1]
    nn.init.uniform_(last.weight, -3e-3, 3e-3)
    nn.init.uniform_(last.bias, -3e-3, 3e-3)
    return net


class GoalActor(nn.Module):
    """Deterministic actor ``a = tanh(MLP([s, g] / input_scale)) * half_range + offset``.

    With ``goal_dim=0`` the goal input is dropped (HACx's exploration policy pi_e).
    ``input_scale`` (one value per input, optional) divides the input: HAC feeds raw
    states (None, the default). ``goal_projection`` (``(P, c)``, the linear map from a
    state to the goal's space, optional) feeds the goal as ``g - (s P + c)``, an offset
    from where the state already is, instead of HAC's absolute goal. ``action_range``
    (``(P, c, r)``, optional) proposes around the state instead of anywhere in the bounds:
    ``a = clamp(s P + c + tanh(...) * r, low, high)`` (a subgoal within ``r`` of the state's
    projection; this project's option, HAC proposes anywhere).

    Examples:
        >>> import torch
        >>> actor = GoalActor(obs_dim=4, goal_dim=2, action_low=[-1, -1], action_high=[1, 3])
        >>> actor(torch.zeros(5, 4), torch.zeros(5, 2)).shape
        torch.Size([5, 2])
    """

    def __init__(
        self,
        obs_dim: int,
        goal_dim: int,
        action_low: Sequence[float] | np.ndarray,
        action_high: Sequence[float] | np.ndarray,
        hidden: Sequence[int] = D.HIDDEN,
        *,
        input_scale: Sequence[float] | np.ndarray | None = None,
        goal_projection: tuple[np.ndarray, np.ndarray] | None = None,
        action_range: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        low = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        high = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        if low.shape != high.shape or low.ndim != 1 or bool((low >= high).any()):
            raise ValueError(f"GoalActor: action_low < action_high required (1-D), got {low} and {high}")
        self.obs_dim, self.goal_dim, self.action_dim = obs_dim, goal_dim, int(low.numel())
        self.register_buffer("half_range", (high - low) / 2)
        self.register_buffer("offset", (high + low) / 2)
        self.register_buffer("low", low, persistent=False)
        self.register_buffer("high", high, persistent=False)
        self.net = _mlp(obs_dim + goal_dim, self.action_dim, hidden)
        _input_scale(self, obs_dim + goal_dim, input_scale)
        _projection(self, "goal_proj", obs_dim, goal_dim, goal_projection)
        _projection(self, "range_proj", obs_dim, self.action_dim, None if action_range is None else action_range[:2])
        if action_range is not None:
            r = torch.as_tensor(np.asarray(action_range[2], dtype=np.float32)).reshape(-1)
            if r.numel() != self.action_dim or not bool((r > 0).all() & torch.isfinite(r).all()):
                raise ValueError(f"GoalActor: action_range needs {self.action_dim} finite half-widths > 0, got {r.tolist()}")
            self.half_range = r  # the tanh's scale: the box's half-width around the state

    def preactivation(self, observation: torch.Tensor, goal: torch.Tensor | None = None) -> torch.Tensor:
        """The tanh's argument ``MLP([s, g] / input_scale)`` (where a saturated actor shows)."""
        x = observation if self.goal_dim == 0 else torch.cat(
            [observation, _relative(goal, observation, self.goal_proj, self.goal_proj_offset)], -1)
        if self.in_scale is not None:
            x = x / self.in_scale
        return self.net(x)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor | None = None) -> torch.Tensor:
        return self.squash(self.preactivation(observation, goal), observation)

    def squash(self, z: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """The action of a pre-activation ``z`` (:meth:`preactivation`) at ``observation``."""
        if self.range_proj is None:
            return torch.tanh(z) * self.half_range + self.offset
        centre = observation @ self.range_proj + self.range_proj_offset
        return torch.clamp(centre + torch.tanh(z) * self.half_range, self.low, self.high)

    def box(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(low, high)`` of the actions the actor can take at ``observation`` (its box, clipped to the
        bounds, its centre clipped into them first: :func:`action_box`, the collector's)."""
        if self.range_proj is None:
            return self.low.expand(*observation.shape[:-1], -1), self.high.expand(*observation.shape[:-1], -1)
        centre = torch.clamp(observation @ self.range_proj + self.range_proj_offset, self.low, self.high)
        return (torch.maximum(centre - self.half_range, self.low), torch.minimum(centre + self.half_range, self.high))

    @property
    def action_range(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(P, c, r)`` as float64 arrays (see the class docstring), or None: the whole ``[low, high]``."""
        if self.range_proj is None:
            return None
        return _numpy(self.range_proj), _numpy(self.range_proj_offset), _numpy(self.half_range)

    def numpy_snapshot(self) -> "_NumpyActor":
        """A frozen float64 numpy copy for the collector's per-step hot loop.

        A 3x64 MLP costs ~5 us in numpy against ~40 us through torch's per-op
        dispatch on one sample; the weights only change between batches.
        """
        return _NumpyActor(self)


def _numpy(t: torch.Tensor | None) -> np.ndarray | None:
    return None if t is None else t.detach().cpu().double().numpy().copy()


def _numpy_relative(x: np.ndarray, obs: np.ndarray, mat: np.ndarray | None, off: np.ndarray | None) -> np.ndarray:
    return x if mat is None else x - (obs @ mat + off)  # :func:`_relative` in numpy


class _NumpyActor:
    def __init__(self, actor: GoalActor) -> None:
        self.layers = _numpy_layers(actor.net)
        self.half_range, self.offset = _numpy(actor.half_range), _numpy(actor.offset)
        self.in_scale = _numpy(actor.in_scale)
        self.goal_proj, self.goal_proj_offset = _numpy(actor.goal_proj), _numpy(actor.goal_proj_offset)
        self.goal_dim = actor.goal_dim
        self.low, self.high, self.action_range = _numpy(actor.low), _numpy(actor.high), actor.action_range

    def __call__(self, observation: np.ndarray, goal: np.ndarray | None) -> np.ndarray:
        x = observation if self.goal_dim == 0 else np.concatenate(
            [observation, _numpy_relative(goal, observation, self.goal_proj, self.goal_proj_offset)], -1)
        if self.in_scale is not None:
            x = x / self.in_scale
        z = _numpy_mlp(self.layers, x)
        if self.action_range is None:
            return np.tanh(z) * self.half_range + self.offset
        mat, off, r = self.action_range
        return np.clip(observation @ mat + off + np.tanh(z) * r, self.low, self.high)


class BoundedCritic(nn.Module):
    """Q-function bounded in ``[-q_bound, 0]``: ``-q_bound * sigmoid(MLP([s, g, a]) + q_offset)``.

    ``q_offset = -ln(q_bound / q_init - 1)`` so that a fresh critic outputs about
    ``-q_init`` (HAC: 0.067) everywhere. With ``goal_dim=0`` there is no goal input.
    ``output="linear"`` drops the sigmoid: ``-q_init + MLP(...)``, unbounded, its gradient
    alive at the floor (the loss still clips the targets to ``[-q_bound, 0]``).
    ``input_scale`` divides ``[s, g, a]`` as in :class:`GoalActor`; ``goal_projection`` and
    ``action_projection`` (a subgoal action) feed ``g`` and ``a`` as offsets from the state's
    projection into their spaces, as :class:`GoalActor`'s ``goal_projection``.

    Examples:
        >>> import torch
        >>> critic = BoundedCritic(obs_dim=4, goal_dim=2, action_dim=2, q_bound=10)
        >>> q = critic(torch.zeros(3, 4), torch.zeros(3, 2), torch.zeros(3, 2))
        >>> bool(((q > -0.07) & (q < -0.06)).all())
        True
    """

    def __init__(
        self,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        q_bound: float,
        hidden: Sequence[int] = D.HIDDEN,
        q_init: float = 0.067,
        output: str = "sigmoid",
        *,
        input_scale: Sequence[float] | np.ndarray | None = None,
        goal_projection: tuple[np.ndarray, np.ndarray] | None = None,
        action_projection: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        if q_bound <= q_init:
            raise ValueError(f"BoundedCritic: q_bound must be > q_init={q_init}, got {q_bound}")
        if output not in ("sigmoid", "linear"):
            raise ValueError(f"BoundedCritic: output must be 'sigmoid' or 'linear', got {output!r}")
        self.goal_dim, self.output, self.q_init = goal_dim, output, float(q_init)
        self.q_bound = float(q_bound)
        self.q_offset = -math.log(q_bound / q_init - 1.0)
        self.net = _mlp(obs_dim + goal_dim + action_dim, 1, hidden)
        _input_scale(self, obs_dim + goal_dim + action_dim, input_scale)
        _projection(self, "goal_proj", obs_dim, goal_dim, goal_projection)
        _projection(self, "action_proj", obs_dim, action_dim, action_projection)

    def _features(self, observation: torch.Tensor, *inputs: torch.Tensor) -> torch.Tensor:
        # inputs = (goal, action) or (action,) when goal_dim == 0
        *goal, action = inputs
        if goal:
            goal = [_relative(goal[0], observation, self.goal_proj, self.goal_proj_offset)]
        action = _relative(action, observation, self.action_proj, self.action_proj_offset)
        x = torch.cat([observation, *goal, action], -1)
        return x if self.in_scale is None else x / self.in_scale

    def logits(self, observation: torch.Tensor, *inputs: torch.Tensor) -> torch.Tensor:
        """The sigmoid argument ``MLP(...) + q_offset`` (where a saturated critic shows; sigmoid output only)."""
        return self.net(self._features(observation, *inputs)) + self.q_offset

    def _value(self, net: nn.Module, x: torch.Tensor) -> torch.Tensor:
        if self.output == "linear":
            return net(x) - self.q_init
        return -self.q_bound * torch.sigmoid(net(x) + self.q_offset)

    def forward(self, observation: torch.Tensor, *inputs: torch.Tensor) -> torch.Tensor:
        return self._value(self.net, self._features(observation, *inputs))


def _numpy_layers(net: nn.Module) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(_numpy(m.weight).T.copy(), _numpy(m.bias)) for m in net.modules() if isinstance(m, nn.Linear)]


def _numpy_mlp(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    *hidden, (w, b) = layers
    for hw, hb in hidden:
        x = np.maximum(x @ hw + hb, 0.0)
    return x @ w + b


class Level(nn.Module):
    """A level of a HAC/HACx hierarchy: actor and critic ``TensorDictModule`` s.

    Level 0 acts with primitive actions; levels ``> 0`` act with subgoals (the
    action space is the subgoal space). The top level's goal is the end goal.
    A level can carry an exploration head (HACx's pi_e with its own critic):
    ``explore_actor`` / ``explore_critic`` read only ``"observation"``.

    Keys: the actor reads ``("observation", "goal")`` and writes ``"action"``;
    the critic reads ``("observation", "goal", "action")`` and writes
    ``"state_action_value"``.

    Args:
        index: the level number (0 = primitive actions).
        obs_dim: state dimension.
        goal_dim: dimension of the goals this level receives.
        action_low, action_high: bounds of this level's actions.
        horizon: H, the number of attempts this level gets per goal.

    Keyword Args:
        hidden: hidden layer sizes (HAC: 3x64).
        noise: Gaussian noise std as a fraction of the action half-range.
        random_action_prob: probability of a uniform random action in training.
        q_bound: the critic's bound (default ``horizon``, HAC's ``-H``).
        explore: whether to add HACx's exploration head.
        explore_critic: its critic's output, ``"sigmoid"`` (HAC's bounded critic) or
            ``"linear"`` (see :class:`BoundedCritic`).
        input_scale: ``(state, goal, action)`` divisors of the networks' inputs (one array
            each; see :class:`GoalActor`), or None for HAC's raw inputs.
        goal_projection, action_projection: ``(P, c)`` linear maps from the state to the
            goal's and (above level 0) the subgoal action's space: the networks then read
            goals and subgoal actions as offsets from the state (``goal_input="relative"``),
            or None for HAC's absolute inputs.
        action_range: ``(P, c, r)``: the actors (pi_g and pi_e) propose actions within ``r``
            of the state's projection ``s P + c`` (see :class:`GoalActor`), or None for
            HAC's whole ``[action_low, action_high]``. Noise and random actions follow the box.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> lvl = Level(0, obs_dim=4, goal_dim=2, action_low=[-1, -1], action_high=[1, 1], horizon=10)
        >>> td = TensorDict({"observation": torch.zeros(8, 4), "goal": torch.zeros(8, 2)}, [8])
        >>> lvl.critic(lvl.actor(td))["state_action_value"].shape
        torch.Size([8, 1])
    """

    def __init__(
        self,
        index: int,
        obs_dim: int,
        goal_dim: int,
        action_low: Sequence[float] | np.ndarray,
        action_high: Sequence[float] | np.ndarray,
        horizon: int,
        *,
        hidden: Sequence[int] = D.HIDDEN,
        noise: float = D.NOISE,
        random_action_prob: float = D.RANDOM_ACTION_PROB,
        q_bound: float | None = None,
        explore: bool = False,
        explore_critic: str = D.EXPLORE_CRITIC,
        input_scale: tuple[Sequence[float], Sequence[float], Sequence[float]] | None = None,
        goal_projection: tuple[np.ndarray, np.ndarray] | None = None,
        action_projection: tuple[np.ndarray, np.ndarray] | None = None,
        action_range: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        if horizon < 1:
            raise ValueError(f"Level {index}: horizon (H) must be >= 1, got {horizon}")
        if noise < 0 or not 0 <= random_action_prob <= 1:
            raise ValueError(
                f"Level {index}: noise must be >= 0 and random_action_prob in [0, 1], "
                f"got noise={noise}, random_action_prob={random_action_prob}"
            )
        self.index, self.obs_dim, self.goal_dim, self.horizon = index, obs_dim, goal_dim, horizon
        self.noise, self.random_action_prob = float(noise), float(random_action_prob)
        self.q_bound = float(horizon if q_bound is None else q_bound)
        self.register_buffer("action_low", torch.as_tensor(np.asarray(action_low, dtype=np.float32)))
        self.register_buffer("action_high", torch.as_tensor(np.asarray(action_high, dtype=np.float32)))
        adim = int(self.action_low.numel())
        self.action_dim = adim
        S, G, A = range(3)

        def scale(*parts):  # the divisor of a network that reads (state, goal, action)[parts], in that order
            return None if input_scale is None else np.concatenate([np.ravel(input_scale[p]) for p in parts])

        self.actor = TensorDictModule(
            GoalActor(obs_dim, goal_dim, action_low, action_high, hidden, input_scale=scale(S, G),
                      goal_projection=goal_projection, action_range=action_range),
            in_keys=["observation", "goal"],
            out_keys=["action"],
        )
        self.critic = TensorDictModule(
            BoundedCritic(obs_dim, goal_dim, adim, self.q_bound, hidden, input_scale=scale(S, G, A),
                          goal_projection=goal_projection, action_projection=action_projection),
            in_keys=["observation", "goal", "action"],
            out_keys=["state_action_value"],
        )
        self.explore_actor: TensorDictModule | None = None
        self.explore_critic: TensorDictModule | None = None
        if explore:
            self.explore_actor = TensorDictModule(
                GoalActor(obs_dim, 0, action_low, action_high, hidden, input_scale=scale(S), action_range=action_range),
                in_keys=["observation"],
                out_keys=["action"],
            )
            self.explore_critic = TensorDictModule(
                BoundedCritic(obs_dim, 0, adim, self.q_bound, hidden, output=explore_critic,
                              input_scale=scale(S, A), action_projection=action_projection),
                in_keys=["observation", "action"],
                out_keys=["state_action_value"],
            )

    @property
    def has_explorer(self) -> bool:
        return self.explore_actor is not None

    @property
    def action_range(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The actors' ``(P, c, r)`` (float64), or None: actions anywhere in the bounds."""
        return self.actor.module.action_range

    def extra_repr(self) -> str:
        return (
            f"index={self.index}, horizon={self.horizon}, goal_dim={self.goal_dim}, "
            f"action_dim={self.action_dim}, noise={self.noise}, explore={self.has_explorer}"
        )
