"""open_drawer: pull open the top, middle or bottom drawer of a cabinet.

Scene: a fixed cabinet facing the robot (small random offset and heading) with three drawers,
each a link on a prismatic joint (with friction) carrying a front plate and a vertical bar
handle. The gripper holds a handle through a fixed constraint to the drawer link
(SimWorld.add_object grasp_links) and pulls it straight out along the joint axis.
Success: the instructed drawer is open by >= OPENED m.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation, Slerp

from .base import (
    ChoiceTask,
    Part,
    TaskEpisode,
    compound_shapes,
    fixed_base_multibody,
    joint_position,
    keyframe,
    set_joint_friction,
    set_joint_limits,
    tool_down,
    tool_horizontal,
)

PLACES = ('bottom', 'middle', 'top')  # drawer link / joint index 0, 1, 2
DEPTH, WIDTH = 0.20, 0.26  # m, cabinet body
PLINTH = 0.03  # m, gap under the bottom drawer
DRAWER_H = 0.08  # m, height of one drawer slot
WALL = 0.01  # m
STANDOFF = 0.035  # m, handle bar centre in front of the drawer front
TRAVEL = 0.19  # m, joint limit
PULL = 0.13  # m, how far the expert pulls
OPENED = 0.10  # m, success threshold
FRICTION = 3.0  # N, drawer slide friction
GREY = (0.55, 0.55, 0.58, 1.0)


class OpenDrawerEpisode(TaskEpisode):
    """The cabinet body and the index of the instructed drawer."""

    def __init__(self, task, variation, instruction, body: int, drawer: int) -> None:
        super().__init__(task, variation, instruction)
        self.body = body
        self.drawer = drawer

    def openings(self, world) -> list[float]:
        """How far each drawer is out (m), [bottom, middle, top]."""
        return [joint_position(world, self.body, j) for j in range(len(PLACES))]

    def success(self, world) -> bool:
        return self.openings(world)[self.drawer] >= OPENED

    def state(self, world) -> dict:
        return {'openings': [round(o, 4) for o in self.openings(world)]}

    def expert_keyframes(self, world):
        c = world.client
        pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=c)
        yaw = float(pb.getEulerFromQuaternion(orn)[2])
        inward = np.array([np.cos(yaw), np.sin(yaw), 0.0])  # the cabinet's +x, into it
        link = pb.getLinkState(
            self.body, self.drawer, computeForwardKinematics=True, physicsClientId=c
        )
        handle = np.array(link[4]) - inward * (DEPTH / 2 + STANDOFF)
        rot = tool_horizontal(yaw)  # tool z into the cabinet, fingers closing across the bar
        out = handle - inward * PULL
        name = PLACES[self.drawer]
        # Tilt the gripper from pointing down to horizontal in two halves, well in front of
        # the cabinet: a quarter turn in one go can leave IK's warm start at a joint limit.
        ready = handle - inward * 0.16
        ready[2] = max(ready[2], 0.15)
        half = Slerp([0.0, 1.0], Rotation.concatenate([tool_down(yaw), rot]))([0.5])[0]
        return [
            keyframe(ready + [0, 0, 0.05], half, True, True, 'tilt the gripper forwards'),
            keyframe(ready, rot, True, True, 'face the cabinet'),
            keyframe(handle, rot, False, False, f'grasp the {name} handle'),
            keyframe(out, rot, False, True, f'pull the {name} drawer out'),
            keyframe(out, rot, True, True, 'let go'),
            keyframe(out - inward * 0.04, rot, True, True, 'back off'),
        ]


class OpenDrawer(ChoiceTask):
    """Three variations: which drawer."""

    name = 'open_drawer'
    choices = PLACES
    template = 'open the {} drawer'
    # Where the cabinet's centre is drawn (m, link_base): x range, and |y| range with a random
    # side (0 = centred: y in +-y_max).
    x_range = (0.70, 0.74)
    y_range = (0.0, 0.08)

    def build(self, world, variation, rng) -> OpenDrawerEpisode:
        drawer = self.check_variation(variation)
        body = build_cabinet(world, rng, self.x_range, self.y_range)
        return OpenDrawerEpisode(self.name, variation, self.instruction(variation), body, drawer)


def build_cabinet(world, rng, x_range, y_range) -> int:
    """Add the three-drawer cabinet, drawn in x_range and +-y_range (m), facing the robot.

    Returns its body (drawer links / prismatic joints 0, 1, 2 = bottom, middle, top; the
    gripper may hold their handles).
    """
    c = world.client
    # Far enough out that the pulled handle stays where the horizontal gripper reaches well.
    xy = np.array([rng.uniform(*x_range), _offset(rng, y_range)])
    # Facing the robot's base, give or take a little.
    yaw = float(np.arctan2(xy[1], xy[0]) + rng.uniform(-0.15, 0.15))
    height = PLINTH + len(PLACES) * DRAWER_H + WALL
    d, w = DEPTH / 2, WIDTH / 2
    shell = [
        Part((d, w, PLINTH / 2), (0, 0, PLINTH / 2), GREY),
        Part((d, w, WALL / 2), (0, 0, height - WALL / 2), GREY),
        Part((d, WALL / 2, height / 2), (0, w - WALL / 2, height / 2), GREY),
        Part((d, WALL / 2, height / 2), (0, -w + WALL / 2, height / 2), GREY),
        Part((WALL / 2, w, height / 2), (d - WALL / 2, 0, height / 2), GREY),
    ]
    col, vis = compound_shapes(c, shell)
    front = (0.9, 0.9, 0.92, 1.0)
    metal = (0.2, 0.2, 0.2, 1.0)
    drawer_parts = [
        Part((0.008, w - WALL - 0.003, DRAWER_H / 2 - 0.004), (-d + 0.008, 0, 0), front),
        Part((0.0075, 0.0075, 0.035), (-d - STANDOFF, 0, 0), metal),  # the bar
        Part((STANDOFF / 2, 0.005, 0.004), (-d - STANDOFF / 2, 0, 0.031), metal),
        Part((STANDOFF / 2, 0.005, 0.004), (-d - STANDOFF / 2, 0, -0.031), metal),
        Part((d - 0.02, w - WALL - 0.005, 0.004), (0, 0, -DRAWER_H / 2 + 0.008), front),
    ]
    shapes = [compound_shapes(c, drawer_parts) for _ in PLACES]
    n = len(PLACES)
    body = fixed_base_multibody(
        world,
        (col, vis),
        shapes,
        [[0, 0, PLINTH + (k + 0.5) * DRAWER_H] for k in range(n)],
        pb.JOINT_PRISMATIC,
        [-1, 0, 0],
        0.3,
        [*xy, 0.0],
        yaw,
    )
    set_joint_limits(world, body, range(n), 0.0, TRAVEL)
    set_joint_friction(world, body, range(n), FRICTION)
    world.add_object(body, grasp_links=tuple(range(n)))
    return body


def _offset(rng: np.random.Generator, magnitude: tuple[float, float]) -> float:
    """Return y in +-[lo, hi] with a random sign; lo 0 draws uniformly in [-hi, hi] (m)."""
    lo, hi = magnitude
    if lo <= 0.0:
        return float(rng.uniform(-hi, hi))
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))


class OpenDrawerNewPosition(OpenDrawer):
    """open_n (Table 6): open_drawer with the cabinet off to one side, 14-20 cm from the centre."""

    name = 'open_n'
    base_task = 'open_drawer'
    x_range = (0.66, 0.70)
    y_range = (0.14, 0.20)
