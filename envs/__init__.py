"""hacx_envs: goal navigation domains in dm_control suite style.

```python
import hacx_envs
env = hacx_envs.load("ant", "four_rooms", task_kwargs={"random": 0})
spec = env.task.hierarchy_spec          # a HierarchySpec
ts = env.reset(); ts.observation["state"], ts.observation["goal"]
```

Domains: ``ant`` (HAC's ant) and ``point`` (a cheap ball twin); tasks in each:
``four_rooms``, ``open_field``, ``spiral_maze``, ``reacher``, and :func:`make_task` for
your own maze. No torch here.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from typing import Any, Optional, Sequence, Union

# Without a display dm_control's default backend (GLFW) warns "DISPLAY environment variable is
# missing" at import: choose a headless backend first (EGL, else OSMesa), unless the user chose one.
if (sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ
        and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")):
    for _backend, _lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(_lib):
            os.environ["MUJOCO_GL"] = _backend
            break

from dm_control.rl import control  # noqa: E402

from . import ant, layouts, point  # noqa: E402
from .goal_spec import GoalSpace, HierarchySpec  # noqa: E402

__all__ = ["load", "make_task", "ALL_TASKS", "TASKS_BY_DOMAIN", "GoalSpace", "HierarchySpec", "layouts", "ant", "point"]

_DOMAINS = {"ant": ant, "point": point}

#: Every (domain name, task name) pair.
ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (domain_name, task_name) for domain_name, module in _DOMAINS.items() for task_name in module.SUITE
)

#: Domain name -> task names.
TASKS_BY_DOMAIN: dict[str, tuple[str, ...]] = {name: tuple(module.SUITE) for name, module in _DOMAINS.items()}


def load(
    domain_name: str,
    task_name: str,
    task_kwargs: Optional[dict[str, Any]] = None,
    environment_kwargs: Optional[dict[str, Any]] = None,
) -> control.Environment:
    """Returns an environment from a domain and a task name, as ``dm_control.suite.load``.

    Args:
      domain_name: ``"ant"`` or ``"point"``.
      task_name: ``"four_rooms"``, ``"open_field"``, ``"spiral_maze"`` or ``"reacher"``.
      task_kwargs: keyword arguments of the task factory, e.g. ``{"random": 0}`` (a seed
        or a ``numpy.random.RandomState``), ``max_actions``, ``gear`` (ant).
      environment_kwargs: keyword arguments for ``control.Environment``
        (e.g. ``flat_observation``).

    Raises:
      ValueError: if the domain or the task does not exist (the message lists valid names).
    """
    if domain_name not in _DOMAINS:
        raise ValueError(f"Domain {domain_name!r} does not exist; valid domains: {sorted(_DOMAINS)}")
    domain = _DOMAINS[domain_name]
    if task_name not in domain.SUITE:
        raise ValueError(
            f"Task {task_name!r} does not exist in domain {domain_name!r}; "
            f"valid tasks: {sorted(domain.SUITE)}"
        )
    task_kwargs = dict(task_kwargs or {})
    if environment_kwargs is not None:
        task_kwargs["environment_kwargs"] = environment_kwargs
    return domain.SUITE[task_name](**task_kwargs)


def make_task(
    walker: str,
    layout: Union[layouts.Layout, str, Sequence[str]],
    *,
    cell: Optional[float] = None,
    time_limit: Optional[float] = None,
    random=None,
    environment_kwargs: Optional[dict[str, Any]] = None,
    **task_kwargs: Any,
) -> control.Environment:
    """A navigation task for ``walker`` in your own layout, with its hierarchy spec as the built-in tasks'.

    Args:
      walker: ``"ant"`` or ``"point"``.
      layout: a :class:`~hacx_envs.layouts.Layout`, or a text grid (``#`` wall, ``.`` free,
        ``S`` start cells, ``G`` goal cells; a text may begin with ``cell: <m>`` and
        ``name: <name>`` lines) read by :func:`~hacx_envs.layouts.grid_layout` with the
        walker's ``CLEARANCE`` (start and goal drawn that far from walls).
      cell: a grid's cell size in metres (or its ``cell:`` line).
      time_limit, random, environment_kwargs: as the suite's factories.
      task_kwargs: the walker's ``make_task`` options: ``max_actions`` (default: 5x the
        actions the shortest path takes at the walker's speed), thresholds,
        ``subgoal_velocity``; point: ``speed``; ant: ``gear``, ``flip_threshold``.

    Raises:
      ValueError: one line, for an unknown walker or a bad layout (no start, no goal, an
        unreachable goal, a region too close to a wall, ...).

    >>> env = make_task("point", "cell: 2\\n#######\\n#S.#.G#\\n#.....#\\n#######", speed=0.2, random=0)
    >>> env.task.layout.half_size, env.task.layout.start.low.tolist()  # 7 x 7 cells of 2 m; S shrunk by 0.5 m
    (5.0, [-4.5, 1.5])
    """
    if walker not in _DOMAINS:
        raise ValueError(f"Walker {walker!r} does not exist; valid walkers: {sorted(_DOMAINS)}")
    module = _DOMAINS[walker]
    if not isinstance(layout, layouts.Layout):
        layout = layouts.grid_layout(layout, cell, clearance=module.CLEARANCE)
    elif cell is not None:
        raise ValueError("make_task: cell is for text grids; a Layout has its walls already")
    return module.make_task(layout, time_limit, random, environment_kwargs, **task_kwargs)
