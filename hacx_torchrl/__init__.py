"""hacx_torchrl: HAC Explore (HACx) as TorchRL components."""

from __future__ import annotations

from hacx_torchrl.collector import HierarchicalCollector, level_key, split_batch
from hacx_torchrl.collector_process import CollectorProcess
from hacx_torchrl.goal_env import GoalEnv
from hacx_torchrl.hierarchy import PRESETS, Hierarchy, HierarchyConfig, preset
from hacx_torchrl.curiosity import CuriosityReward, ForwardModel
from hacx_torchrl.extensions import Extension
from hacx_torchrl.csv_logger import CSVLogger
from hacx_torchrl.level import BoundedCritic, GoalActor, Level
from hacx_torchrl.loss import HACLoss
from hacx_torchrl.replay import hac_buffer_size, make_replay_buffers
from hacx_torchrl.rnd import RNDCurriculum
from hacx_torchrl.trainer import Trainer, TrainerConfig, exploration_batch
from hacx_torchrl.transition import TransitionType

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
