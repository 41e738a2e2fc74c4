"""Shared fixtures for hacx_envs tests. MUJOCO_GL must be set before mujoco is imported."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def gl_available() -> None:
    """Skip rendering tests when no OpenGL backend works (e.g. no libEGL on the machine)."""
    from dm_control import mujoco

    try:
        mujoco.Physics.from_xml_string("<mujoco/>").render(8, 8)
    except Exception as exc:  # noqa: BLE001 - any GL failure means: cannot render here
        pytest.skip(
            f"no OpenGL for MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({type(exc).__name__}: {exc}); "
            "install libegl1 libegl-mesa0 libgl1-mesa-dri (or libosmesa6 with MUJOCO_GL=osmesa)"
        )
