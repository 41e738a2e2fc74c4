# This source code is licensed under the MIT license found in the
# LICENSE file in the root directory of this source tree.
"""HACx's Random Network Distillation curriculum as a TorchRL transform."""
from __future__ import annotations

import copy
import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data.tensor_specs import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.modules import MLP

from hacx_torchrl import defaults as D
from hacx_torchrl.flat_adam import FlatAdam

__all__ = ["RNDCurriculum"]

# Uniform points drawn over the bounds at init to measure the target code spread.
_CALIBRATION_SAMPLES = 4096
# Points pushed through the networks at once when scoring the whole visited store.
_EVAL_CHUNK = 65536
# First allocation of the visited store; it doubles up to ``visited_capacity``.
_INITIAL_STORE_ROWS = 1024


class _FourierMLP(nn.Module):
    """Random Fourier features of a normalised input followed by an MLP.

    The fixed features ``[sin(z @ B), cos(z @ B)]`` give the network spatial
    detail at a chosen scale; a plain ReLU MLP on ``(x, y)`` is so smooth that a
    predictor fitted on a few metres generalises to the whole field.
    """

    def __init__(
        self,
        *,
        in_features: int,
        out_features: int,
        num_features: int,
        scale: float,
        hidden: Sequence[int],
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        freqs = torch.randn(in_features, num_features, generator=generator)
        self.register_buffer("freqs", freqs * (math.pi * scale))
        self.mlp = MLP(
            in_features=2 * num_features,
            out_features=out_features,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        proj = z @ self.freqs
        return self.mlp(torch.cat([proj.sin(), proj.cos()], dim=-1))


def _strip_next(key: NestedKey) -> NestedKey:
    """Returns ``key`` relative to the ``"next"`` sub-tensordict."""
    if isinstance(key, tuple) and len(key) > 1 and key[0] == "next":
        return key[1:] if len(key) > 2 else key[1]
    return key


class RNDCurriculum(Transform):
    """HACx's RND novelty curriculum: a sparse "new state" reward that is constant within a phase.

    HAC Explore (HACx) gives its exploration subgoal policy the reward ``R = 0``
    if a goal-space point ``h(s)`` is *new* and ``R = -1`` otherwise, where a
    point is new iff the trainable predictor ``f_theta`` misses the fixed random
    target ``f_hat`` by more than ``epsilon``. The predictor is frozen for a phase
    of ``phase_episodes`` episodes so that the reward is stationary, then one
    large update on the states visited so far shrinks the new region. Repeated,
    this is a curriculum that pushes the frontier of visited states outward.

    Novelty is made scale-free in two ways (this project's choices; the paper
    gives no numbers):

    - inputs are mapped from ``[input_low, input_high]`` to ``[-1, 1]`` before
      both networks, so no setting depends on the units or the size of the
      field: the spatial resolution is a fixed fraction of the bounds (on a
      400 m field raise ``fourier_scale`` for detail finer than ~16 m);
    - the error is measured in units of the target's own code spread:
      ``novelty(x) = rms(f_theta(z) - f_hat(z)) / code_scale`` where
      ``code_scale`` is the RMS deviation of ``f_hat`` codes from their mean over
      uniform inputs on the bounds, measured once at init. A predictor that
      knows nothing but the mean code scores about ``1``; the random initial
      predictor scores 2-3 on average (so at init every point is new). ``epsilon`` is a threshold on this number.

    Both networks are a fixed random Fourier-feature layer (``fourier_features``
    frequencies drawn as ``pi * fourier_scale * N(0, 1)``) followed by a ReLU MLP.
    Without it the predictor generalises from a few visited metres to the whole
    field and nothing stays new.

    The visited store is a reservoir sample (Algorithm R, driven by the
    transform's own seeded ``torch.Generator``): once full, it stays a uniform
    sample of everything recorded, so early regions are not forgotten as they
    would be with a FIFO. Updates use one persistent Adam optimizer.

    Defaults (this project's choices) were tuned on a 50 m x 50 m square: after
    one update on a disc of radius 3 m, the disc's novelty falls to about
    ``0.1`` while points 2 m outside it score about ``1`` and points 5 m or more
    away about ``1.5``, against ``epsilon = 0.5``. With these sizes one update
    (500 steps, plus scoring a full 100k-point store twice) takes 1-2 s on CPU.

    Why not subclass :class:`~torchrl.envs.transforms.RNDTransform`: its reward
    is a running-normalised MSE updated every step by :class:`~torchrl.objectives.RNDLoss`
    and its running statistics change with every step, whereas HACx needs a
    binary reward that stays fixed for a whole phase, a visited store and a
    phase schedule owned by the transform, and a replay-buffer path
    (:meth:`forward`) that recomputes rewards with the current phase.

    Keys: ``in_keys``/``out_keys`` are written as in a stored transition (under
    ``"next"``). :meth:`forward` (replay-buffer samples) uses them as given;
    on the env path :meth:`_step` receives the ``"next"`` sub-tensordict, so the
    leading ``"next"`` is stripped there. The reward spec gains an
    :class:`~torchrl.data.Unbounded` entry, so the env has two reward keys and
    ``env.reward_key`` raises; use ``env.reward_keys``. A transform has one
    parent, so to share one instance between an env and a replay buffer pass
    its bound method: ``TensorDictReplayBuffer(..., transform=rnd.forward)``.

    Keyword Args:
        in_keys (list of NestedKey): one key holding goal-space points of shape
            ``[..., dim]``. Defaults to ``[("next", "achieved_goal")]``.
        out_keys (list of NestedKey): one key for the reward, shape ``[..., 1]``.
            Defaults to ``[("next", "exploration_reward")]``.
        input_low (sequence of float or torch.Tensor): lower goal-space bounds, shape ``[dim]``.
        input_high (sequence of float or torch.Tensor): upper goal-space bounds, shape ``[dim]``.
        code_dim (int): ``d``, the code size. Default: ``32`` (a 32-dim error
            concentrates well, so at init every point is new).
        hidden (tuple of int): MLP hidden sizes of both networks. Default: ``(128, 128)``.
        fourier_features (int): random frequencies of both networks. Default: ``64``.
        fourier_scale (float): frequency scale in the normalised input. At
            ``3.0`` novelty climbs from about ``0.1`` at the edge of a visited
            region to ``1`` within about 1/25 of the bounds' width (2 m on a
            50 m square); the border narrows roughly like ``1 / fourier_scale``,
            but larger values need more predictor capacity or ``update_steps``
            to fit large visited regions. Default: ``3.0``.
        epsilon (float): novelty threshold, in units of ``code_scale``. Default: ``0.5``.
        phase_episodes (int): ``N``, episodes per phase. Default: ``defaults.RND_PHASE`` (20).
        update_steps (int): Adam steps of the end-of-phase update. Default: ``500``.
        batch_size (int): points per Adam step, drawn with replacement from the store. Default: ``256``.
        lr (float): Adam learning rate. Default: ``1e-3``.
        visited_capacity (int): size of the visited reservoir. Default: ``100_000``.
        record_on_step (bool): if ``True``, :meth:`_step` also records the points
            it scores. Default: ``False`` (the trainer calls :meth:`record`, so
            nothing is counted twice). It is a plain attribute: set it to
            ``False`` around evaluation rollouts. (It does not follow
            ``self.training`` because :class:`~torchrl.envs.TransformedEnv`
            puts its transforms in eval mode.)
        seed (int, optional): seeds both networks, the calibration and the
            transform's generator. Default: ``None`` (drawn from torch's global RNG).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rnd = RNDCurriculum(input_low=[-25.0, -25.0], input_high=[25.0, 25.0],
        ...                     phase_episodes=2, update_steps=200, seed=0)
        >>> near, far = torch.zeros(1, 2), torch.tensor([[15.0, 15.0]])
        >>> rnd.is_new(near), rnd.is_new(far)
        (tensor([True]), tensor([True]))
        >>> rnd.record(torch.rand(2000, 2) * 4 - 2)  # the agent stayed near the origin
        >>> rnd.end_episode(), rnd.end_episode()  # the second episode ends the phase
        (False, True)
        >>> rnd.phase, rnd.is_new(near), rnd.is_new(far)
        (1, tensor([False]), tensor([True]))
        >>> batch = TensorDict({("next", "achieved_goal"): torch.cat([near, far])}, [2])
        >>> rnd(batch)["next", "exploration_reward"]  # replay-buffer path
        tensor([[-1.],
                [ 0.]])
    """

    def __init__(
        self,
        *,
        input_low: Sequence[float] | torch.Tensor,
        input_high: Sequence[float] | torch.Tensor,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        code_dim: int = 32,
        hidden: Sequence[int] = (128, 128),
        fourier_features: int = 64,
        fourier_scale: float = 3.0,
        epsilon: float = D.RND_EPSILON,
        phase_episodes: int = D.RND_PHASE,
        update_steps: int = D.RND_UPDATE_STEPS,
        batch_size: int = 256,
        lr: float = 1e-3,
        visited_capacity: int = 100_000,
        record_on_step: bool = False,
        seed: int | None = None,
    ) -> None:
        if in_keys is None:
            in_keys = [("next", "achieved_goal")]
        if out_keys is None:
            out_keys = [("next", "exploration_reward")]
        in_keys, out_keys = list(in_keys), list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(
                f"RNDCurriculum: in_keys and out_keys must hold exactly one key each, got "
                f"in_keys={in_keys}, out_keys={out_keys}"
            )
        low, high = self._check_bounds(input_low, input_high)
        _check_int("code_dim", code_dim, 1)
        hidden = tuple(hidden)
        if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ValueError(f"RNDCurriculum: hidden must be a tuple of ints >= 1, got {hidden}")
        _check_int("fourier_features", fourier_features, 1)
        _check_positive("fourier_scale", fourier_scale)
        _check_positive("epsilon", epsilon)
        _check_int("phase_episodes", phase_episodes, 1)
        _check_int("update_steps", update_steps, 1)
        _check_int("batch_size", batch_size, 1)
        _check_positive("lr", lr)
        _check_int("visited_capacity", visited_capacity, 1)
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise ValueError(f"RNDCurriculum: seed must be an int or None, got {seed!r}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)

        self.input_dim = int(low.shape[0])
        self.code_dim = code_dim
        self.epsilon = float(epsilon)
        self.phase_episodes = phase_episodes
        self.update_steps = update_steps
        self.batch_size = batch_size
        self.visited_capacity = visited_capacity
        self.record_on_step = record_on_step
        self.register_buffer("input_low", low)
        self.register_buffer("input_high", high)

        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64))
        self._generator = torch.Generator().manual_seed(seed)
        # nn.Linear initialises from the global RNG: seed it locally, leave the caller's untouched.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            net_kwargs = {
                "in_features": self.input_dim,
                "out_features": code_dim,
                "num_features": fourier_features,
                "scale": float(fourier_scale),
                "hidden": hidden,
                "generator": self._generator,
            }
            self.target = _FourierMLP(**net_kwargs).requires_grad_(False)
            self.predictor = _FourierMLP(**net_kwargs)
        self.optimizer = FlatAdam(self.predictor.parameters(), lr=lr)

        with torch.no_grad():
            u = torch.rand(_CALIBRATION_SAMPLES, self.input_dim, generator=self._generator)
            codes = self.target(u * 2 - 1)
            spread = (codes - codes.mean(0)).pow(2).mean().sqrt()
        self.register_buffer("code_scale", spread)

        # Grows by doubling (see _grow_store); saved through get_extra_state, sliced to its fill.
        rows = min(visited_capacity, _INITIAL_STORE_ROWS)
        self.register_buffer("_visited", torch.zeros(rows, self.input_dim), persistent=False)
        self.num_visited = 0
        self.num_seen = 0
        self.episodes = 0
        self.phase = 0
        self.last_metrics: dict[str, float] = {}

    # ------------------------------------------------------------------
    # Validation helpers
    # ------------------------------------------------------------------

    @staticmethod
    def _check_bounds(low: Any, high: Any) -> tuple[torch.Tensor, torch.Tensor]:
        low = torch.as_tensor(low, dtype=torch.float32).detach().clone()
        high = torch.as_tensor(high, dtype=torch.float32).detach().clone()
        if low.ndim != 1 or high.ndim != 1 or low.shape != high.shape or low.numel() == 0:
            raise ValueError(
                f"RNDCurriculum: input_low and input_high must be 1-D with one shape [dim], got "
                f"{tuple(low.shape)} and {tuple(high.shape)}"
            )
        if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
            raise ValueError(f"RNDCurriculum: input_low and input_high must be finite, got {low} and {high}")
        if not (low < high).all():
            raise ValueError(
                f"RNDCurriculum: input_low must be < input_high in every dimension, got "
                f"input_low={low.tolist()}, input_high={high.tolist()}"
            )
        return low, high

    def _check_points(self, x: torch.Tensor, name: str = "x") -> torch.Tensor:
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"RNDCurriculum: {name} must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim == 0 or x.shape[-1] != self.input_dim:
            raise ValueError(
                f"RNDCurriculum: {name} must have shape [..., {self.input_dim}] (the goal-space "
                f"dim of input_low/input_high), got {tuple(x.shape)}"
            )
        return x.detach().to(device=self.input_low.device, dtype=torch.float32)

    # ------------------------------------------------------------------
    # Novelty and reward
    # ------------------------------------------------------------------

    def _normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.input_low) * (2.0 / (self.input_high - self.input_low)) - 1.0

    def _error(self, x: torch.Tensor) -> torch.Tensor:
        z = self._normalize(x)
        return (self.predictor(z) - self.target(z)).pow(2).mean(-1)

    @torch.no_grad()
    def novelty(self, x: torch.Tensor) -> torch.Tensor:
        """Per-point novelty ``rms(f_theta - f_hat) / code_scale``, shape ``x.shape[:-1]``.

        Args:
            x (torch.Tensor): goal-space points, shape ``[..., dim]``.
        """
        x = self._check_points(x)
        return self._error(x).sqrt() / self.code_scale

    def is_new(self, x: torch.Tensor) -> torch.Tensor:
        """Whether each point is new (``novelty > epsilon``), a bool tensor of shape ``x.shape[:-1]``.

        Args:
            x (torch.Tensor): goal-space points, shape ``[..., dim]``.
        """
        return self.novelty(x) > self.epsilon

    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """HACx's exploration reward: ``0.`` if new, ``-1.`` otherwise, shape ``[..., 1]``, float32.

        Args:
            x (torch.Tensor): goal-space points, shape ``[..., dim]``.
        """
        return self.is_new(x).float().sub(1.0).unsqueeze(-1)

    # ------------------------------------------------------------------
    # Visited store and curriculum
    # ------------------------------------------------------------------

    def _grow_store(self, rows: int) -> None:
        if rows <= self._visited.shape[0]:
            return
        new_rows = min(self.visited_capacity, max(rows, 2 * self._visited.shape[0]))
        grown = self._visited.new_zeros(new_rows, self.input_dim)
        grown[: self.num_visited] = self._visited[: self.num_visited]
        self._visited = grown

    @torch.no_grad()
    def record(self, x: torch.Tensor) -> None:
        """Adds visited goal-space points to the visited reservoir.

        Until ``visited_capacity`` points are stored every point is kept; after
        that the ``t``-th point recorded replaces a random slot with probability
        ``visited_capacity / t`` (Algorithm R), so the store stays a uniform
        sample of all points ever recorded. The predictor is not touched.

        Args:
            x (torch.Tensor): goal-space points, shape ``[..., dim]``; must be finite.
        """
        x = self._check_points(x).reshape(-1, self.input_dim)
        if not torch.isfinite(x).all():
            raise ValueError("RNDCurriculum: record() got non-finite goal-space points")
        cap, n = self.visited_capacity, self.num_visited
        fill = min(cap - n, x.shape[0])
        if fill > 0:
            self._grow_store(n + fill)
            self._visited[n : n + fill] = x[:fill]
            self.num_visited = n + fill
        rest = x[fill:]
        if rest.shape[0]:
            # 1-based rank of each remaining point among all points ever recorded.
            rank = torch.arange(1, rest.shape[0] + 1, dtype=torch.float64) + (self.num_seen + fill)
            slot = (torch.rand(rest.shape[0], generator=self._generator, dtype=torch.float64) * rank).long()
            keep = slot < cap
            slot, kept = slot[keep], rest[keep.to(rest.device)]
            if slot.numel():
                # Sequential semantics: when two points hit one slot, the later one wins.
                slot, order = torch.sort(slot, stable=True)
                last = torch.ones_like(slot, dtype=torch.bool)
                last[:-1] = slot[1:] != slot[:-1]
                self._visited[slot[last].to(self._visited.device)] = kept[order[last].to(kept.device)]
        self.num_seen += x.shape[0]

    @property
    def visited(self) -> torch.Tensor:
        """The stored visited points, shape ``[num_visited, dim]`` (a view)."""
        return self._visited[: self.num_visited]

    def end_episode(self, num_episodes: int = 1) -> bool:
        """Counts finished episodes and runs :meth:`update` when a phase of ``phase_episodes`` ends.

        Args:
            num_episodes (int): episodes that just ended (e.g. several batched envs). Default: ``1``.

        Returns:
            whether the predictor was updated (and :attr:`phase` advanced). A phase
            that ends with an empty visited store is skipped with a warning.
        """
        _check_int("num_episodes", num_episodes, 0)
        before = self.episodes // self.phase_episodes
        self.episodes += num_episodes
        if self.episodes // self.phase_episodes == before:
            return False
        if self.num_visited == 0:
            warnings.warn(
                "RNDCurriculum: a phase ended with no visited states recorded; the update is skipped",
                stacklevel=2,
            )
            return False
        self.update()
        return True

    @torch.no_grad()
    def _score_store(self) -> tuple[float, float]:
        """Mean squared code error and fraction of new points over the whole store."""
        sq_sum, new_sum = 0.0, 0
        thresh = (self.epsilon * self.code_scale) ** 2
        for chunk in self.visited.split(_EVAL_CHUNK):
            err = self._error(chunk)
            sq_sum += float(err.sum())
            new_sum += int((err > thresh).sum())
        return sq_sum / self.num_visited, new_sum / self.num_visited

    def update(self) -> dict[str, float]:
        """Runs the end-of-phase predictor update on the visited store and advances :attr:`phase`.

        ``update_steps`` Adam steps on the mean squared code error, each on
        ``batch_size`` points drawn with replacement from the store.

        Returns:
            metrics: ``loss_before``/``loss_after`` (mean squared code error over
            the store), ``frac_new_before``/``frac_new_after`` (of the stored
            points), ``num_visited``, ``phase`` (the new phase) and ``time_s``.
        """
        if self.num_visited == 0:
            raise RuntimeError("RNDCurriculum.update: the visited store is empty; call record() first")
        start = time.perf_counter()
        loss_before, new_before = self._score_store()
        data, device = self.visited, self._visited.device
        with torch.enable_grad():
            for _ in range(self.update_steps):
                idx = torch.randint(self.num_visited, (self.batch_size,), generator=self._generator)
                loss = self._error(data[idx.to(device)]).mean()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
        loss_after, new_after = self._score_store()
        self.phase += 1
        self.last_metrics = {
            "loss_before": loss_before,
            "loss_after": loss_after,
            "frac_new_before": new_before,
            "frac_new_after": new_after,
            "num_visited": float(self.num_visited),
            "phase": float(self.phase),
            "time_s": time.perf_counter() - start,
        }
        return dict(self.last_metrics)

    # ------------------------------------------------------------------
    # Transform hooks
    # ------------------------------------------------------------------

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return self.reward(obs).to(obs.device)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        in_key, out_key = _strip_next(self.in_keys[0]), _strip_next(self.out_keys[0])
        x = next_tensordict.get(in_key, None)
        if x is None:
            if self.missing_tolerance:
                return next_tensordict
            raise KeyError(f"RNDCurriculum: '{in_key}' not found in the step output {next_tensordict}")
        next_tensordict.set(out_key, self._apply_transform(x))
        if self.record_on_step:
            self.record(x)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the current phase's reward for a batch of stored transitions (replay-buffer path).

        Reads ``in_keys[0]`` and writes ``out_keys[0]`` exactly as given (by
        default the nested ``("next", ...)`` keys), so sampled transitions get
        the reward of the *current* phase, not the one they were collected in.
        """
        x = tensordict.get(self.in_keys[0], None)
        if x is None:
            if self.missing_tolerance:
                return tensordict
            raise KeyError(f"RNDCurriculum: '{self.in_keys[0]}' not found in {tensordict}")
        tensordict.set(self.out_keys[0], self._apply_transform(x))
        return tensordict

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        in_key = _strip_next(self.in_keys[0])
        if in_key in observation_spec.keys(True, True):
            shape = observation_spec[in_key].shape
            if len(shape) == 0 or shape[-1] != self.input_dim:
                raise ValueError(
                    f"RNDCurriculum: observation '{in_key}' has shape {tuple(shape)}, expected "
                    f"[..., {self.input_dim}] to match input_low/input_high"
                )
        elif not self.missing_tolerance:
            raise KeyError(
                f"RNDCurriculum: observation '{in_key}' not in the env's observation spec "
                f"(keys: {list(observation_spec.keys(True, True))})"
            )
        return observation_spec

    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        shape, device = (*reward_spec.shape, 1), reward_spec.device
        parent = self.parent
        if parent is not None:
            for key in parent.reward_keys:
                if key in reward_spec.keys(True, True):
                    shape, device = reward_spec[key].shape, reward_spec[key].device
                    break
        reward_spec[_strip_next(self.out_keys[0])] = Unbounded(shape=shape, device=device, dtype=torch.float32)
        return reward_spec

    def transform_output_spec(self, output_spec: Composite) -> Composite:
        # The base method checks out_keys against spec keys, which never carry the "next"
        # prefix our keys are written with; only the observation and reward specs change here.
        output_spec = output_spec.clone()
        output_spec["full_observation_spec"] = self.transform_observation_spec(output_spec["full_observation_spec"])
        output_spec["full_reward_spec"] = self.transform_reward_spec(output_spec["full_reward_spec"])
        return output_spec

    # ------------------------------------------------------------------
    # Checkpointing
    # ------------------------------------------------------------------

    def get_extra_state(self) -> dict[str, Any]:
        """Curriculum state for ``state_dict()``: store, counters, generator and optimizer state."""
        return {
            "visited": self.visited.clone(),
            "num_visited": self.num_visited,
            "num_seen": self.num_seen,
            "episodes": self.episodes,
            "phase": self.phase,
            "generator": self._generator.get_state(),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
        }

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restores what :meth:`get_extra_state` saved."""
        visited = torch.as_tensor(state["visited"], dtype=torch.float32)
        if visited.ndim != 2 or visited.shape[1] != self.input_dim or visited.shape[0] > self.visited_capacity:
            raise ValueError(
                f"RNDCurriculum: saved visited store has shape {tuple(visited.shape)}, expected "
                f"[<= visited_capacity={self.visited_capacity}, {self.input_dim}]"
            )
        n = visited.shape[0]
        rows = min(self.visited_capacity, max(n, _INITIAL_STORE_ROWS))
        store = torch.zeros(rows, self.input_dim, device=self.input_low.device)
        store[:n] = visited.to(store.device)
        self._visited = store
        self.num_visited = n
        self.num_seen = int(state["num_seen"])
        self.episodes = int(state["episodes"])
        self.phase = int(state["phase"])
        self._generator.set_state(state["generator"])
        self.optimizer.load_state_dict(state["optimizer"])

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}(in_keys={self.in_keys}, out_keys={self.out_keys}, "
            f"epsilon={self.epsilon}, phase={self.phase}, episodes={self.episodes}, "
            f"num_visited={self.num_visited})"
        )


def _check_int(name: str, value: Any, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ValueError(f"RNDCurriculum: {name} must be an int >= {minimum}, got {value!r}")


def _check_positive(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"RNDCurriculum: {name} must be a finite number > 0, got {value!r}")
