"""hacx_envs: goal navigation domains in dm_control suite style.

```python
import hacx_envs
env = hacx_envs.load("ant", "four_rooms", task_kwargs={"random": 0})
spec = env.task.hierarchy_spec          # a HierarchySpec
ts = env.reset(); ts.observation["state"], ts.observation["goal"]
```

Domains: ``ant`` (HAC's ant) and ``point`` (a cheap ball twin); tasks in each:
``four_rooms``, ``open_field``, ``spiral_maze``, ``reacher``. No torch here.
"""

from __future__ import annotations

from typing import Any, Optional

from dm_control.rl import control

from . import ant, layouts, point
from .goal_spec import GoalSpace, HierarchySpec

__all__ = ["load", "ALL_TASKS", "TASKS_BY_DOMAIN", "GoalSpace", "HierarchySpec", "layouts", "ant", "point"]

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
