"""The ant: HAC's model numbers, flip recovery, walls that collide."""

import mujoco
import numpy as np
import pytest

import hacx_envs
from hacx_envs import ant


def _env(task="reacher", **kwargs):
    env = hacx_envs.load("ant", task, task_kwargs={"random": 0, **kwargs})
    env.reset()
    return env


def test_hac_model_numbers():
    env = _env("four_rooms")
    m = env.physics.model
    assert m.opt.timestep == 0.02 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.nq == 15 and m.nv == 14 and m.nu == 8
    assert np.all(m.actuator_gear[:, 0] == 15) and np.all(m.actuator_ctrlrange == [-1, 1])
    named = env.physics.named.model
    assert named.geom_size["torso_geom", 0] == 0.25
    assert np.allclose(np.degrees(named.jnt_range["hip_1"]), [-30, 30])
    assert np.allclose(np.degrees(named.jnt_range["ankle_1"]), [30, 70])
    assert np.allclose(np.degrees(named.jnt_range["ankle_2"]), [-70, -30])
    assert np.all(m.dof_armature[6:] == 1) and np.all(m.dof_damping[6:] == 1)
    assert np.allclose(named.geom_friction["torso_geom"], [1, 0.5, 0.5])
    assert _env("reacher", gear=16).physics.model.actuator_gear[0, 0] == 16  # HAC's reacher


def test_initial_pose_is_hacs():
    env = _env("four_rooms")
    state = env.reset().observation["state"]
    assert state.shape == (29,) and state.dtype == np.float64
    assert np.array_equal(state[2:15], [0.55, 1, 0, 0, 0, 0, 1, 0, -1, 0, -1, 0, 1])
    assert np.all(state[15:] == 0)
    assert np.all(env.task.layout.start.contains(state[:2]))


def test_walls_collide_with_every_ant_geom():
    m = _env("four_rooms").physics.model
    names = [m.geom(i).name for i in range(m.ngeom)]
    walls = [i for i, n in enumerate(names) if n.startswith("wall")]
    body = [i for i in range(m.ngeom) if m.geom_bodyid[i] != 0]
    assert len(walls) == 10 and len(body) == 13
    for w in walls + [names.index("floor")]:
        for g in body:
            assert (m.geom_contype[g] & m.geom_conaffinity[w]) or (m.geom_contype[w] & m.geom_conaffinity[g])


def test_ant_on_its_back_is_upright_after_the_next_step_in_place():
    env = _env("reacher")
    physics = env.physics
    physics.data.qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # 180 degrees about x: on its back
    physics.forward()
    assert physics.torso_upright() < -0.99
    xy = physics.data.qpos[:2].copy()
    ts = env.step(np.zeros(8))
    state = ts.observation["state"]
    assert env.task.flips == 1
    assert physics.torso_upright() > 0.999
    assert np.linalg.norm(state[:2] - xy) < 0.1  # in place
    assert state[2] == ant.INIT_HEIGHT and np.array_equal(state[7:15], ant.INIT_JOINTS)
    assert np.all(state[15:] == 0)
    # It keeps walking from there; the count resets with the episode.
    env.step(np.zeros(8))
    assert env.task.flips == 1 and physics.torso_upright() > 0.9
    env.reset()
    assert env.task.flips == 0


def test_flip_keeps_heading():
    env = _env("reacher")
    yaw = 0.7
    # Yaw 0.7 about z, then on its back (180 degrees about the body x axis).
    q = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    flip = np.array([0.0, 1.0, 0.0, 0.0])
    w1, x1, y1, z1 = q
    w2, x2, y2, z2 = flip
    env.physics.data.qpos[3:7] = (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )
    env.physics.forward()
    env.step(np.zeros(8))
    quat = env.physics.data.qpos[3:7]
    assert env.task.flips == 1
    assert np.isclose(2 * np.arctan2(quat[3], quat[0]), yaw, atol=0.05)


def test_tilted_ant_is_not_flipped():
    env = _env("reacher")
    angle = np.radians(60)  # tilted, not upside down
    env.physics.data.qpos[3:7] = (np.cos(angle / 2), np.sin(angle / 2), 0, 0)
    env.physics.forward()
    env.step(np.zeros(8))
    assert env.task.flips == 0


@pytest.mark.parametrize("threshold", [0.5])
def test_flip_threshold_is_a_task_kwarg(threshold):
    env = _env("reacher", flip_threshold=threshold)
    angle = np.radians(80)  # z axis z component 0.17 < 0.5
    env.physics.data.qpos[3:7] = (np.cos(angle / 2), np.sin(angle / 2), 0, 0)
    env.physics.forward()
    env.step(np.zeros(8))
    assert env.task.flips == 1
