"""hacx_torchrl: HAC Explore (HACx) as TorchRL components.

The names below are imported on first use (PEP 562), so that ``import hacx_torchrl.run_config``
or a recipe's ``--help`` does not import torch, torchrl and dm_control; ``from hacx_torchrl import
Trainer`` imports what ``Trainer`` needs.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

# each public name, and the submodule that defines it
_SOURCES = {
    "HierarchicalCollector": "collector", "level_key": "collector", "split_batch": "collector",
    "CollectorProcess": "collector_process",
    "GoalEnv": "goal_env",
    "PRESETS": "presets",  # plain dicts: no torch
    "Hierarchy": "hierarchy", "HierarchyConfig": "hierarchy", "preset": "hierarchy",
    "CuriosityReward": "curiosity", "ForwardModel": "curiosity",
    "Extension": "extensions",
    "CSVLogger": "csv_logger",
    "BoundedCritic": "level", "GoalActor": "level", "Level": "level",
    "HACLoss": "loss",
    "hac_buffer_size": "replay", "make_replay_buffers": "replay",
    "RNDCurriculum": "rnd",
    "Trainer": "trainer", "TrainerConfig": "trainer", "exploration_batch": "trainer",
    "TransitionType": "transition",
}

__all__ = [
    "BoundedCritic",
    "CSVLogger",
    "CollectorProcess",
    "CuriosityReward",
    "Extension",
    "ForwardModel",
    "GoalActor",
    "GoalEnv",
    "HACLoss",
    "HierarchicalCollector",
    "Hierarchy",
    "HierarchyConfig",
    "Level",
    "PRESETS",
    "RNDCurriculum",
    "Trainer",
    "TrainerConfig",
    "TransitionType",
    "exploration_batch",
    "hac_buffer_size",
    "level_key",
    "make_replay_buffers",
    "preset",
    "split_batch",
]


def __getattr__(name: str):
    if name not in _SOURCES:  # a submodule (``from hacx_torchrl import defaults``) is the import system's to find
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_SOURCES[name]}"), name)
    globals()[name] = value  # once imported, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs: the names as eager imports
    from hacx_torchrl.collector import HierarchicalCollector, level_key, split_batch
    from hacx_torchrl.collector_process import CollectorProcess
    from hacx_torchrl.csv_logger import CSVLogger
    from hacx_torchrl.curiosity import CuriosityReward, ForwardModel
    from hacx_torchrl.extensions import Extension
    from hacx_torchrl.goal_env import GoalEnv
    from hacx_torchrl.hierarchy import Hierarchy, HierarchyConfig, preset
    from hacx_torchrl.level import BoundedCritic, GoalActor, Level
    from hacx_torchrl.loss import HACLoss
    from hacx_torchrl.presets import PRESETS
    from hacx_torchrl.replay import hac_buffer_size, make_replay_buffers
    from hacx_torchrl.rnd import RNDCurriculum
    from hacx_torchrl.trainer import Trainer, TrainerConfig, exploration_batch
    from hacx_torchrl.transition import TransitionType
