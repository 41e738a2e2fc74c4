"""Test-session setup shared by tests/ and the doctests of hacx_torchrl/ and envs/."""

import logging
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported anywhere
import torchrl  # noqa: E402,F401  (it sets its logger's level on import)

# torchrl logs an INFO line per storage it allocates, on stdout: it would break doctest output.
logging.getLogger("torchrl").setLevel(logging.WARNING)
