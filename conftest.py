"""Test-session setup shared by tests/ and the doctests of hacx_torchrl/ and envs/."""

import hashlib
import logging
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported anywhere
import torchrl  # noqa: E402,F401  (it sets its logger's level on import)

# torchrl logs an INFO line per storage it allocates, on stdout: it would break doctest output.
logging.getLogger("torchrl").setLevel(logging.WARNING)


def _folder_digest(root) -> dict:
    """Every file's path -> SHA-256, plus each folder's listing: what "unchanged" means for a run folder."""
    out = {}
    for d, dirs, files in os.walk(root):
        out[os.path.relpath(d, root) + "/"] = sorted(dirs + files)
        for f in files:
            with open(os.path.join(d, f), "rb") as fh:
                out[os.path.relpath(os.path.join(d, f), root)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture
def folder_digest():
    """The function ``folder_digest(root) -> dict`` (a fixture, so no test module imports a helper)."""
    return _folder_digest
