"""slide_block: push the block (not grasped) onto the target square of the instructed colour.

Scene: a 4.5 cm block and four flat coloured target squares (visual only) around it, one on
each side of it, colours shuffled per seed; the whole layout is shifted and turned a little.
Success: the block's centre lies within TARGET_TOLERANCE of the instructed target's centre.
"""

from __future__ import annotations

import numpy as np

from .base import (
    FINGER_HALF_THICKNESS,
    FINGERTIP_BELOW_TCP,
    ChoiceTask,
    TaskEpisode,
    add_box,
    body_position,
    keyframe,
    rgba,
    tool_down,
    yaw_rotation,
)

TARGET_COLOURS = ('green', 'blue', 'rose', 'yellow')
BLOCK_HALF = 0.0225  # m
TARGET_HALF = 0.04  # m, half side of a target square
TARGET_DISTANCE = 0.12  # m, block centre to target centre
TARGET_TOLERANCE = 0.03  # m, block centre to target centre for success
PUSH_HEIGHT = 0.016  # m, fingertip height above the table while pushing
BLOCK_RGBA = (0.35, 0.22, 0.12, 1.0)  # dark wood: not one of the target colours
PUSH_STEPS = 3  # the push is split so each joint-space segment stays straight


class SlideBlockEpisode(TaskEpisode):
    """The block body and the target centres (link_base xy, m) by colour."""

    def __init__(
        self,
        task,
        variation,
        instruction,
        block: int,
        targets: dict[str, np.ndarray],
        colour: str,
        block_half: float = 0.0225,
    ) -> None:
        super().__init__(task, variation, instruction)
        self.block = block
        self.targets = targets
        self.colour = colour
        self.block_half = block_half

    def distance(self, world) -> float:
        """Return the xy distance of the block's centre from the instructed target's centre, m."""
        return float(
            np.linalg.norm(body_position(world, self.block)[:2] - self.targets[self.colour])
        )

    def success(self, world) -> bool:
        return self.distance(world) < TARGET_TOLERANCE

    def state(self, world) -> dict:
        return {'distance': round(self.distance(world), 4)}

    def expert_keyframes(self, world):
        start = body_position(world, self.block)[:2]
        goal = self.targets[self.colour]
        d = (goal - start) / np.linalg.norm(goal - start)
        rot = tool_down(float(np.arctan2(d[1], d[0])))  # a flat finger side faces the push
        z = PUSH_HEIGHT + FINGERTIP_BELOW_TCP
        contact = self.block_half + FINGER_HALF_THICKNESS
        behind = start - d * (contact + 0.03)
        end = goal - d * contact
        kfs = [
            keyframe([*behind, z + 0.12], rot, False, True, 'close the gripper behind it'),
            keyframe([*behind, z], rot, False, False, 'lower behind the block'),
        ]
        for k in range(1, PUSH_STEPS + 1):
            p = behind + (end - behind) * k / PUSH_STEPS
            kfs.append(
                keyframe(
                    [*p, z],
                    rot,
                    False,
                    True,
                    f'push towards the {self.colour} target ({k}/{PUSH_STEPS})',
                )
            )
        back = end - d * 0.03
        kfs.append(keyframe([*back, z + 0.1], rot, False, True, 'lift away'))
        return kfs


class SlideBlock(ChoiceTask):
    """Four target colours."""

    name = 'slide_block'
    choices = TARGET_COLOURS
    template = 'slide the block to {} target'
    block_half = BLOCK_HALF  # m

    def build(self, world, variation, rng) -> SlideBlockEpisode:
        colour = TARGET_COLOURS[self.check_variation(variation)]
        centre = np.array([rng.uniform(0.40, 0.46), rng.uniform(-0.06, 0.06)])
        layout_yaw = rng.uniform(-0.3, 0.3)
        R = yaw_rotation(layout_yaw)
        sides = [np.array(v, float) for v in ((1, 0), (0, 1), (-1, 0), (0, -1))]
        order = rng.permutation(len(TARGET_COLOURS))
        targets: dict[str, np.ndarray] = {}
        for side, k in zip(sides, order):
            xy = centre + R @ side * TARGET_DISTANCE
            targets[TARGET_COLOURS[k]] = xy
            add_box(
                world,
                (TARGET_HALF, TARGET_HALF, 0.0005),
                (*xy, 0.0006),
                layout_yaw,
                rgba(TARGET_COLOURS[k]),
                collision=False,
            )
        block_yaw = layout_yaw + rng.uniform(-0.2, 0.2)
        block = add_box(
            world,
            (self.block_half,) * 3,
            (*centre, self.block_half),
            block_yaw,
            BLOCK_RGBA,
            mass=0.1,
            grasp_links=(),
        )
        return SlideBlockEpisode(
            self.name, variation, self.instruction(variation), block, targets, colour,
            self.block_half,
        )  # fmt: skip


class SlideLarge(SlideBlock):
    """slide_l (Table 6): slide_block with a 6 cm block instead of 4.5 cm."""

    name = 'slide_l'
    base_task = 'slide_block'
    block_half = 0.03


class SlideSmall(SlideBlock):
    """slide_s (Table 6): slide_block with a 3 cm block."""

    name = 'slide_s'
    base_task = 'slide_block'
    block_half = 0.015
