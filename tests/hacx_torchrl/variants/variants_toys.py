"""Shared by the variants' tests: the walled grid the returns route round, and the extensions' look-ups."""

from __future__ import annotations

import numpy as np

from hacx_torchrl.variants import Returns, RouteImitation

# Start and goal on one row with a wall between them: the straight line is blocked, the way round is
# down two rows, across and up (about 13 m). ROUND: that way over 1 m cell centres, ending in every
# cell the goal may be drawn in ([3.5, 4.5] x [1.5, 2.5]).
WALLED = "cell: 2\n#######\n#S.#.G#\n#.....#\n#######"
ROUND = np.array([[-3.5, y] for y in (2.5, 1.5, 0.5)] + [[x, -0.5] for x in np.arange(-3.5, 4.0)]
                 + [[3.5, y] for y in (0.5, 1.5, 2.5)] + [[4.5, 2.5], [4.5, 1.5]])


def returns_of(owner) -> Returns:
    """The one :class:`Returns` among a trainer's or a collector's extensions."""
    [r] = [e for e in owner.extensions if isinstance(e, Returns)]
    return r


def route_imitation_of(owner) -> RouteImitation:
    """The one :class:`RouteImitation` among a trainer's extensions."""
    [r] = [e for e in owner.extensions if isinstance(e, RouteImitation)]
    return r
