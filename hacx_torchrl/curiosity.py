"""CHAC's curiosity: a forward model per level whose prediction error is an intrinsic reward."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import MLP

from hacx_torchrl import defaults as D
from hacx_torchrl.flat_adam import FlatAdam

__all__ = ["ForwardModel", "CuriosityReward"]


class ForwardModel(nn.Module):
    """``f(a, s) -> s'`` (CHAC: MLP over concat[action, state], ReLU, linear output)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: Sequence[int] = (128, 128, 128)) -> None:
        super().__init__()
        self.net = MLP(in_features=action_dim + obs_dim, out_features=obs_dim, num_cells=list(hidden), activation_class=nn.ReLU)
        for m in self.net.modules():
            if isinstance(m, nn.Linear):  # CHAC: Xavier-uniform weights, U(+-1/sqrt(fan_in)) biases
                nn.init.xavier_uniform_(m.weight)
                bound = 1.0 / m.in_features**0.5
                nn.init.uniform_(m.bias, -bound, bound)

    def forward(self, action: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([action, observation], -1))


class CuriosityReward(nn.Module):
    """CHAC's intrinsic reward and reward mixing for one level, applied to sampled batches.

    ``err = mean_dims((f(a, s) - s')^2)``; while fewer than ``err_list_size`` errors
    have been seen, the running min and max are updated with each batch, then frozen
    (CHAC); ``bonus = (err - min) / (max - min) - 1`` (in [-1, 0] until frozen, not
    clipped after, as in CHAC). ``mix`` writes ``r = eta * r_ext + (1 - eta) * bonus``
    into ``("next", "reward")`` of every sampled transition (penalties included); the
    no-bootstrap flags are untouched.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cur = CuriosityReward(obs_dim=3, action_dim=2, err_list_size=100)
        >>> batch = TensorDict({"observation": torch.randn(8, 3), "action": torch.randn(8, 2),
        ...     "next": {"observation": torch.randn(8, 3), "reward": -torch.ones(8, 1)}}, [8])
        >>> bonus = cur.bonus(batch)
        >>> bool(((bonus >= -1) & (bonus <= 0)).all())
        True
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        *,
        hidden: Sequence[int] = (128, 128, 128),
        lr: float = 1e-3,
        eta: float = D.CHAC_ETA,
        err_list_size: int = 1_000_000,
    ) -> None:
        super().__init__()
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"CuriosityReward: eta must be in [0, 1], got {eta}")
        if err_list_size < 1:
            raise ValueError(f"CuriosityReward: err_list_size must be >= 1, got {err_list_size}")
        self.model = ForwardModel(obs_dim, action_dim, hidden)
        self.optimizer = FlatAdam(self.model.parameters(), lr=lr)
        self.eta, self.err_list_size = float(eta), int(err_list_size)
        self.register_buffer("err_min", torch.tensor(float("inf")))
        self.register_buffer("err_max", torch.tensor(-float("inf")))
        self.register_buffer("err_count", torch.tensor(0, dtype=torch.int64))

    def _error(self, batch: TensorDictBase) -> torch.Tensor:
        pred = self.model(batch.get("action"), batch.get("observation"))
        return (pred - batch.get(("next", "observation"))).pow(2).mean(-1)

    @torch.no_grad()
    def bonus(self, batch: TensorDictBase) -> torch.Tensor:
        return self.normalise(self._error(batch)).unsqueeze(-1)

    @torch.no_grad()
    def normalise(self, err: torch.Tensor, *, track: bool = True) -> torch.Tensor:
        """``(err - min) / (max - min) - 1``; ``track=False`` leaves the running min / max as they are
        (a probe's read)."""
        if track and int(self.err_count) < self.err_list_size:
            self.err_min.copy_(torch.minimum(self.err_min, err.min()))
            self.err_max.copy_(torch.maximum(self.err_max, err.max()))
            self.err_count += err.numel()
        span = (self.err_max - self.err_min).clamp_min(1e-12)
        return (err - self.err_min) / span - 1.0

    def mix(self, batch: TensorDictBase) -> TensorDictBase:
        """Replace the batch reward by ``eta * r_ext + (1 - eta) * bonus`` (in place)."""
        r = batch.get(("next", "reward"))
        batch.set(("next", "reward"), self.eta * r + (1.0 - self.eta) * self.bonus(batch))
        return batch

    def get_extra_state(self) -> dict:
        """The forward model's optimizer, so that ``state_dict()`` is the whole reward's state."""
        return {"optimizer": self.optimizer.state_dict()}

    def set_extra_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])

    def update(self, batch: TensorDictBase) -> float:
        """One Adam step of the forward model on the batch (MSE); returns the loss."""
        loss = self._error(batch).mean()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return float(loss.detach())
