"""Deviations from the paper, each its own module attached through the core's extension points.

Each variant says which paper rule it replaces, and docs/algorithm.md ("Variants") gives the
measurement that justifies it (or that it is under ablation).
"""

from hacx_torchrl.variants.count_novelty import CountNovelty
from hacx_torchrl.variants.random_explore import RandomExplore
from hacx_torchrl.variants.returns import Returns
from hacx_torchrl.variants.route_imitation import RouteImitation, RouteImitationLoss

__all__ = ["CountNovelty", "RandomExplore", "Returns", "RouteImitation", "RouteImitationLoss"]
