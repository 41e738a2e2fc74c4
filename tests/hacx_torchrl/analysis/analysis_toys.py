"""What the analysis tests share: a line hierarchy, an actor made constant, and hand-built rows."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from hacx_torchrl import Hierarchy, HierarchyConfig, TransitionType
from toy import line_spec

HA, HG = int(TransitionType.HINDSIGHT_ACTION), int(TransitionType.HINDSIGHT_GOAL)


def line_agent(levels=2, **kw):
    cfg = HierarchyConfig(levels=levels, horizon=3, noise=0.0, random_action_prob=0.0, **kw)
    return Hierarchy(cfg, line_spec())


def constant_actor(level, output_bias) -> None:
    """Zero the actor's last layer and set its bias: the same pre-tanh output for every input."""
    last = list(level.actor.module.net.modules())[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.as_tensor(output_bias, dtype=last.bias.dtype).expand_as(last.bias))


def rows(obs, goal, reward, ttype):
    n = len(obs)
    col = lambda v: torch.tensor(v, dtype=torch.float32).reshape(n, 1)  # noqa: E731
    return TensorDict({"observation": col(obs), "goal": col(goal), "action": torch.zeros(n, 1),
                       "transition_type": torch.tensor(ttype), "next": {"reward": col(reward)}}, [n])
