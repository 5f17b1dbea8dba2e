"""sweep_to_dustpan: sweep the dirt into the short or the tall dustpan with the broom.

Scene: a broom (a 30 cm handle with a 12 cm head across its far end) lying on the table, five
1.2 cm dirt cubes in a small heap, and two dustpans (a flat floor with a back wall and two side
walls, open towards the heap) beyond it, one to each side: the short one with 2 cm walls, the
tall one with 5 cm walls; which side each is on is drawn per seed. Success: every dirt cube
lies on the instructed dustpan's floor (`state` reports how many do).
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from .base import (
    ChoiceTask,
    Part,
    TaskEpisode,
    add_box,
    body_position,
    body_yaw,
    compound_shapes,
    keyframe,
    quat_yaw,
    tool_down,
    wrap_heading,
    yaw_rotation,
)

SIZES = ('short', 'tall')
WALL_HEIGHT = {'short': 0.02, 'tall': 0.05}  # m
PAN_RGBA = {'short': (0.2, 0.45, 0.75, 1.0), 'tall': (0.75, 0.3, 0.2, 1.0)}
PAN_DEPTH, PAN_WIDTH, PAN_WALL = 0.12, 0.18, 0.006  # m: floor along the sweep, across, walls
HANDLE_HALF = (0.15, 0.006, 0.006)  # m, along the broom's x
HEAD_HALF = (0.012, 0.06, 0.012)  # m, across its far end
DIRT_HALF = 0.006  # m
DIRT = 5
GRASP_OFFSET = 0.07  # m, grasp point from the handle's centre, away from the head
REACH = HANDLE_HALF[0] + GRASP_OFFSET  # m, grasp point to the head's centre
SWEEP_HEIGHT = HEAD_HALF[2] + 0.003  # m, the head's centre above the table while sweeping
SWEEP_STEPS = 3


class SweepEpisode(TaskEpisode):
    """The broom, the dirt, and the instructed dustpan's floor centre, heading (into it)."""

    def __init__(
        self, task, variation, instruction, broom: int, dirt: list[int], pan: np.ndarray,
        pan_yaw: float,
    ) -> None:  # fmt: skip
        super().__init__(task, variation, instruction)
        self.broom, self.dirt, self.pan, self.pan_yaw = broom, dirt, pan, pan_yaw

    def in_pan(self, world) -> int:
        """Return how many dirt cubes lie on the instructed dustpan's floor."""
        R = yaw_rotation(self.pan_yaw)
        n = 0
        for b in self.dirt:
            p = body_position(world, b)
            x, y = R.T @ (p[:2] - self.pan)
            n += bool(abs(x) < PAN_DEPTH / 2 and abs(y) < PAN_WIDTH / 2 and p[2] < 0.03)
        return int(n)

    def success(self, world) -> bool:
        return self.in_pan(world) == len(self.dirt)

    def state(self, world) -> dict:
        return {'dirt_in_dustpan': self.in_pan(world)}

    def expert_keyframes(self, world):
        broom = body_position(world, self.broom)
        theta = body_yaw(world, self.broom)
        head_dir = np.array([np.cos(theta), np.sin(theta)])
        grasp_xy = broom[:2] - head_dir * GRASP_OFFSET
        yaw_g = wrap_heading(theta)
        sign = 1.0 if abs(yaw_g - theta) < 1e-9 else -1.0  # the head along +/- tool x
        heap = self.heap  # the layout's, not the settled cubes' mean: the same plan every rebuild
        u = np.array([np.cos(self.pan_yaw), np.sin(self.pan_yaw)])  # the sweep direction
        yaw_s = float(np.arctan2(sign * u[1], sign * u[0]))  # the head along u
        head_start = heap - u * 0.06
        # Stop the head's front 1 cm before the back wall.
        head_end = self.pan + u * (PAN_DEPTH / 2 - PAN_WALL - HEAD_HALF[0] - 0.01)
        start, end = head_start - u * REACH, head_end - u * REACH
        z_grasp = broom[2] + 0.002
        z = SWEEP_HEIGHT + 0.002
        grip, sweep = tool_down(yaw_g), tool_down(yaw_s)
        kfs = [
            keyframe([*grasp_xy, z_grasp], grip, False, False, 'grasp the broom'),
            keyframe([*grasp_xy, 0.15], grip, False, True, 'lift it'),
            keyframe([*start, 0.12], sweep, False, True, 'hold the head behind the dirt'),
            keyframe([*start, z], sweep, False, True, 'lower the head to the table'),
        ]
        for k in range(1, SWEEP_STEPS + 1):
            p = start + (end - start) * k / SWEEP_STEPS
            kfs.append(keyframe([*p, z], sweep, False, True, f'sweep ({k}/{SWEEP_STEPS})'))
        kfs.append(keyframe([*end, 0.12], sweep, False, True, 'lift the broom'))
        return kfs


def _make_dustpan(world, centre, yaw: float, size: str) -> int:
    """Add a dustpan: a floor (visual), back and side walls; local +x points in, open at -x."""
    h = WALL_HEIGHT[size]
    colour = PAN_RGBA[size]
    d, w, t = PAN_DEPTH / 2, PAN_WIDTH / 2, PAN_WALL / 2
    walls = [
        Part((t, w, h / 2), (d - t, 0, h / 2), colour),
        Part((d, t, h / 2), (0, w - t, h / 2), colour),
        Part((d, t, h / 2), (0, -w + t, h / 2), colour),
    ]
    col, vis = compound_shapes(world.client, walls)
    body = pb.createMultiBody(
        0, col, vis, [centre[0], centre[1], 0.0], quat_yaw(yaw), physicsClientId=world.client
    )
    world.add_object(body, grasp_links=())
    add_box(world, (d, w, 0.0005), (*centre, 0.0006), yaw, colour, collision=False)
    return body


class SweepToDustpan(ChoiceTask):
    """Two variations: the short or the tall dustpan."""

    name = 'sweep_to_dustpan'
    choices = SIZES
    template = 'sweep dirt to the {} dustpan'

    def build(self, world, variation, rng) -> SweepEpisode:
        size = SIZES[self.check_variation(variation)]
        heap = np.array([rng.uniform(0.44, 0.50), rng.uniform(-0.03, 0.03)])
        short_left = bool(rng.random() < 0.5)
        pans = {}
        for name in SIZES:
            side = 1.0 if (name == 'short') == short_left else -1.0
            # Both beyond the heap, 52-69 deg to either side: sweeping towards one keeps the
            # gripper (22 cm behind the broom's head) on the robot's side, clear of the other.
            yaw = side * rng.uniform(0.9, 1.2)
            centre = heap + rng.uniform(0.17, 0.20) * np.array([np.cos(yaw), np.sin(yaw)])
            _make_dustpan(world, centre, float(yaw), name)
            pans[name] = (centre, float(yaw))
        pan, pan_yaw = pans[size]
        other = pans[SIZES[1 - SIZES.index(size)]]
        dirt = []
        for i in range(DIRT):
            p = heap + rng.uniform(-0.025, 0.025, 2)
            dirt.append(
                add_box(
                    world, (DIRT_HALF,) * 3, (*p, DIRT_HALF),
                    float(rng.uniform(-0.8, 0.8)), (0.35, 0.3, 0.25, 1.0), mass=0.008,
                )
            )  # fmt: skip
        # The broom near the robot, pointing roughly the way it will sweep, and within a
        # quarter turn of +x: the tool's heading range (tool_down wraps half turns), so the
        # head stays ahead of the gripper when it turns to sweep.
        theta = float(
            np.clip(pan_yaw + rng.uniform(-0.15, 0.15), -np.pi / 2 + 0.05, np.pi / 2 - 0.05)
        )
        c = world.client
        col, vis = compound_shapes(
            c,
            [
                Part(HANDLE_HALF, (0, 0, 0), (0.55, 0.35, 0.17, 1.0)),
                Part(
                    HEAD_HALF,
                    (HANDLE_HALF[0], 0, HEAD_HALF[2] - HANDLE_HALF[2]),
                    (0.9, 0.8, 0.2, 1),
                ),
            ],
        )
        xy = np.array([rng.uniform(0.30, 0.33), 0.0]) - 0.05 * np.array(
            [np.cos(theta), np.sin(theta)]
        )
        broom = pb.createMultiBody(
            0.06, col, vis, [xy[0], xy[1], HANDLE_HALF[2]], quat_yaw(theta), physicsClientId=c
        )
        pb.changeDynamics(broom, -1, lateralFriction=0.6, physicsClientId=c)
        world.add_object(broom, grasp_links=(-1,))
        episode = SweepEpisode(
            self.name, variation, self.instruction(variation), broom, dirt, pan, pan_yaw
        )
        episode.other_pan = other  # (centre, yaw) of the dustpan not named
        episode.heap = heap  # xy, m: where the dirt was heaped
        return episode
