"""MJCF for the parts both domains share: floor, merged walls, markers, cameras, visuals.

Rendering is made cheap on purpose (no multisampling, no shadows, no reflections), and
``znear`` is small so a camera a few metres from the robot still sees it on a 450 m field.
"""

from __future__ import annotations

import numpy as np

from .layouts import Layout

N_SUBGOAL_MARKERS = 4
# Goal yellow (as in the paper's figure); subgoals of levels top-down: red, green, purple, blue.
GOAL_RGBA = "1 0.85 0 0.7"
SUBGOAL_RGBA = ("0.9 0.1 0.1 0.7", "0.1 0.8 0.1 0.7", "0.6 0.2 0.9 0.7", "0.1 0.4 1 0.7")
HIDDEN_Z = -10.0  # markers not in use wait below the floor


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def top_camera_height(layout: Layout, fovy: float = 45.0) -> float:
    """Height at which a straight-down camera with ``fovy`` sees the whole arena (+5 %)."""
    return 1.05 * layout.outer_half_size / np.tan(np.radians(fovy) / 2)


def model_xml(
    name: str,
    layout: Layout,
    *,
    option: str,
    default: str,
    robot: str,
    actuator: str,
    floor_collides: bool,
    surface: str = "",
    goal_size: tuple[float, float, float],
    subgoal_size: tuple[float, float, float],
) -> str:
    """A complete MJCF model: the robot (a worldbody fragment) in the layout's arena.

    ``default`` holds the robot's defaults; they form the class ``robot``, which the
    robot's root body must name as ``childclass`` (so they do not tint the arena).
    ``surface``: extra attributes of the floor and wall geoms (e.g. friction).
    Walls collide with everything (contype = conaffinity = 1). The floor collides only if
    ``floor_collides`` (the ant walks on it; the point slides above it). Markers are sites
    on mocap bodies: sites never collide, so markers cost no collision time.
    Mocap order: the goal marker first, then ``N_SUBGOAL_MARKERS`` subgoal markers.
    """
    outer = layout.outer_half_size
    floor = outer + 2.0
    square = max(1.0, round(outer / 20.0))  # floor checker square in metres
    cam_h = top_camera_height(layout)
    h = layout.wall_half_height
    walls = "\n".join(
        f'    <geom name="wall{i}" type="box" pos="{_f(cx, cy, h)}" size="{_f(hx, hy, h)}" material="wall"'
        f' contype="1" conaffinity="1" group="1" {surface}/>'
        for i, (cx, cy, hx, hy) in enumerate(layout.walls)
    )
    floor_contact = 'contype="1" conaffinity="1"' if floor_collides else 'contype="0" conaffinity="0"'
    markers = [
        f'    <body name="goal_marker" mocap="true" pos="{_f(0, 0, HIDDEN_Z)}">'
        f'<site name="goal_marker" type="box" size="{_f(*goal_size)}" rgba="{GOAL_RGBA}"/></body>'
    ]
    for i, rgba in enumerate(SUBGOAL_RGBA[:N_SUBGOAL_MARKERS]):
        markers.append(
            f'    <body name="subgoal_marker{i}" mocap="true" pos="{_f(0, 0, HIDDEN_Z)}">'
            f'<site name="subgoal_marker{i}" type="box" size="{_f(*subgoal_size)}" rgba="{rgba}"/></body>'
        )
    markers_xml = "\n".join(markers)
    return f"""<mujoco model="{name}_{layout.name}">
  <compiler angle="degree" inertiafromgeom="true"/>
  {option}
  <statistic extent="{_f(1.5 * outer)}" center="0 0 0"/>
  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <map znear="0.001" zfar="{_f(4 * cam_h / (1.5 * outer))}"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8" rgb2="0 0 0" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.15 0.22 0.3"
             width="64" height="64" mark="edge" markrgb="0.3 0.4 0.5"/>
    <material name="grid" texture="grid" texrepeat="{_f(0.5 / square, 0.5 / square)}" texuniform="true" reflectance="0"/>
    <material name="wall" rgba="0.5 0.42 0.35 1" reflectance="0"/>
  </asset>
  <default>
    <default class="robot">
{default}
    </default>
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 {_f(cam_h)}" dir="0 0 -1" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <camera name="top" pos="0 0 {_f(cam_h)}" xyaxes="1 0 0 0 1 0" fovy="45"/>
    <!-- a plane is drawn as quads of its 3rd size: 1 m quads on the 450 m field cost 40 ms a frame -->
    <geom name="floor" type="plane" size="{_f(floor, floor, floor / 8)}" material="grid" {floor_contact} {surface}/>
{walls}
{markers_xml}
{robot}
  </worldbody>
  <actuator>
{actuator}
  </actuator>
</mujoco>
"""
