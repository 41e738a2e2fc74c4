"""Every task renders a non-blank frame from both cameras, markers included."""

import numpy as np
import pytest

import hacx_envs


@pytest.mark.parametrize("domain,task", hacx_envs.ALL_TASKS)
def test_each_task_renders_a_non_blank_frame(gl_available, domain, task):
    env = hacx_envs.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    for camera in ("top", "track"):
        frame = env.physics.render(height=64, width=64, camera_id=camera)
        assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
        assert frame.std() > 5.0, (camera, frame.std())  # not one flat colour


def test_track_camera_sees_the_robot_and_its_markers_on_the_big_field(gl_available):
    """znear is small enough for a camera a few metres from the ant on a 450 m field."""
    env = hacx_envs.load("ant", "open_field", task_kwargs={"random": 0})
    env.reset()
    before = env.physics.render(height=96, width=96, camera_id="track").astype(int)
    xyz = env.physics.named.data.xpos["torso"]
    env.task.set_markers(env.physics, subgoals=[[xyz[0] + 1.0, xyz[1], 0.5, 0.0, 0.0]])
    after = env.physics.render(height=96, width=96, camera_id="track").astype(int)
    # The red subgoal marker appeared next to the ant.
    red = (after[..., 0] > 150) & (after[..., 1] < 80) & (after[..., 2] < 80)
    assert red.sum() > 20 and np.abs(after - before).sum() > 0
    # The ant itself (tan) is in view, not clipped by the near plane.
    tan = (after[..., 0] > 120) & (after[..., 1] > 80) & (after[..., 2] < after[..., 0] - 40)
    assert tan.sum() > 10
