"""put_in_drawer: open the instructed drawer and put the item in it.

Scene: open_drawer's cabinet (same placement) and a 4 cm block (the item) on the table to one
side of it. RLBench keeps the item on top of its cabinet; the xArm6 cannot reach down onto the
top of a cabinet 0.7 m away, so the item lies on the table. The expert opens the drawer as in
open_drawer, turns the gripper down, picks the item and lowers it into the open drawer.
Success: the item lies inside the instructed drawer (within its walls, on its floor) and the
gripper holds nothing.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation, Slerp

from .base import (
    ChoiceTask,
    TaskEpisode,
    add_box,
    body_position,
    body_yaw,
    keyframe,
    pick_and_place,
    tool_down,
)
from .open_drawer import (
    DEPTH,
    DRAWER_H,
    PLACES,
    PULL,
    WALL,
    WIDTH,
    OpenDrawer,
    OpenDrawerEpisode,
    _offset,
    build_cabinet,
)

ITEM_HALF = 0.02  # m
ITEM_RGBA = (0.1, 0.55, 0.3, 1.0)
FLOOR_TOP = -DRAWER_H / 2 + 0.012  # m, the drawer floor's top in the drawer link frame
GRASP_DEPTH = 0.004  # m, grasp point above the item's centre
PLACE_GAP = 0.008  # m, released this far above the drawer floor
LIFT = 0.30  # m, carrying height of the TCP (above the 28 cm cabinet top's front edge)


class PutInDrawerEpisode(TaskEpisode):
    """The cabinet body, the instructed drawer and the item body."""

    def __init__(self, task, variation, instruction, body: int, drawer: int, item: int) -> None:
        super().__init__(task, variation, instruction)
        self.body, self.drawer, self.item = body, drawer, item

    def _drawer_frame(self, world, drawer: int) -> tuple[np.ndarray, np.ndarray]:
        link = pb.getLinkState(
            self.body, drawer, computeForwardKinematics=True, physicsClientId=world.client
        )
        return np.array(link[4]), Rotation.from_quat(link[5]).as_matrix()

    def item_in(self, world) -> int | None:
        """Return the drawer (0 bottom .. 2 top) the item lies in, or None."""
        p = body_position(world, self.item)
        for k in range(len(PLACES)):
            origin, R = self._drawer_frame(world, k)
            x, y, z = R.T @ (p - origin)
            if (
                -DEPTH / 2 < x < DEPTH / 2
                and abs(y) < WIDTH / 2 - WALL
                and FLOOR_TOP < z < FLOOR_TOP + 2 * ITEM_HALF + 0.01
            ):
                return k
        return None

    def success(self, world) -> bool:
        return world.grasped_object is None and self.item_in(world) == self.drawer

    def state(self, world) -> dict:
        return {'item_in': None if self.item_in(world) is None else PLACES[self.item_in(world)]}

    def expert_keyframes(self, world):
        opening = OpenDrawerEpisode(
            self.task, self.variation, self.instruction, self.body, self.drawer
        ).expert_keyframes(world)
        c = world.client
        yaw = float(pb.getEulerFromQuaternion(
            pb.getBasePositionAndOrientation(self.body, physicsClientId=c)[1])[2])  # fmt: skip
        inward = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        origin, _ = self._drawer_frame(world, self.drawer)
        # In the pulled-out part of the drawer, close to its front plate: the drawer above's
        # handle bar overhangs the part next to the cabinet (3.5 cm out, at that drawer's
        # height), where the gripper going down to the bottom drawer would hit it.
        inside = origin - inward * (PULL + DEPTH / 2 - 0.016 - ITEM_HALF - 0.01)
        # Fingers close on the item's faces, and it goes into the drawer as it is held (tool y
        # within 0.45 rad of the drawer's width: the open fingers clear its front and back).
        down = tool_down(body_yaw(world, self.item))
        item = body_position(world, self.item)
        backed = opening[-1].position
        horizontal = Rotation.from_quat(opening[-1].quaternion)
        half = Slerp([0.0, 1.0], Rotation.concatenate([horizontal, down]))([0.5])[0]
        z_place = inside[2] - DRAWER_H / 2 + 0.012 + ITEM_HALF + GRASP_DEPTH + PLACE_GAP
        name = PLACES[self.drawer]
        return (
            opening
            + [
                keyframe(backed + [0, 0, 0.1], half, True, True, 'raise and turn the gripper down'),
                keyframe([item[0], item[1], LIFT], down, True, True, 'above the item'),
            ]
            + pick_and_place(
                [item[0], item[1], item[2] + GRASP_DEPTH],
                [inside[0], inside[1], z_place],
                down,
                LIFT,
                LIFT,
                'the item',
                f'the {name} drawer floor',
            )
        )


class PutInDrawer(ChoiceTask):
    """Three variations: which drawer."""

    name = 'put_in_drawer'
    choices = PLACES
    template = 'put the item in the {} drawer'
    keyframe_budget = 16  # the expert takes 13

    def build(self, world, variation, rng) -> PutInDrawerEpisode:
        drawer = self.check_variation(variation)
        body = build_cabinet(world, rng, OpenDrawer.x_range, OpenDrawer.y_range)
        xy = np.array([rng.uniform(0.36, 0.46), _offset(rng, (0.18, 0.24))])
        item = add_box(
            world,
            (ITEM_HALF,) * 3,
            (*xy, ITEM_HALF),
            float(rng.uniform(-0.3, 0.3)),
            ITEM_RGBA,
            mass=0.05,
            grasp_links=(-1,),
        )
        return PutInDrawerEpisode(
            self.name, variation, self.instruction(variation), body, drawer, item
        )
