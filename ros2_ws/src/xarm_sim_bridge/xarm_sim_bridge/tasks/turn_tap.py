"""turn_tap: turn the left or the right handle of a two-handle tap by a quarter turn.

Scene: a fixed pedestal with two handles (a horizontal bar on a revolute joint about world z,
with friction), left (+y) and right (-y) as seen from the robot; pose and heading vary.
The gripper grasps a handle's bar through a fixed constraint to the handle link
(SimWorld.add_object grasp_links), so turning the wrist about the joint axis turns the handle.
Success: the instructed handle has turned counter-clockwise (seen from above) by >= TURNED rad.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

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
)

SIDES = ('left', 'right')
SPACING = 0.09  # m, handle axis to pedestal centre (along the tap's y)
PEDESTAL_HALF = (0.04, 0.14, 0.03)
HANDLE_Z = 0.10  # m, height of the bars' centre line
BAR_HALF = (0.04, 0.0075, 0.0075)
TURN = np.pi / 2  # rad, the expert's turn
TURNED = 1.2  # rad, success threshold
FRICTION = 0.15  # N m, joint friction torque of a handle


class TurnTapEpisode(TaskEpisode):
    """The tap body; joint 0 is the left handle, joint 1 the right one."""

    def __init__(self, task, variation, instruction, body: int, side: int) -> None:
        super().__init__(task, variation, instruction)
        self.body = body
        self.side = side

    def angles(self, world) -> list[float]:
        """Handle angles (rad), [left, right]."""
        return [joint_position(world, self.body, j) for j in range(2)]

    def success(self, world) -> bool:
        return self.angles(world)[self.side] >= TURNED

    def state(self, world) -> dict:
        return {'angles': [round(a, 3) for a in self.angles(world)]}

    def expert_keyframes(self, world):
        state = pb.getLinkState(
            self.body, self.side, computeForwardKinematics=True, physicsClientId=world.client
        )
        centre = np.array(state[4])
        bar_yaw = float(Rotation.from_quat(state[5]).as_euler('zyx')[0])
        grasp = tool_down(bar_yaw)  # fingers close across the bar
        turned = Rotation.from_euler('z', TURN) * grasp
        name = SIDES[self.side]
        return [
            keyframe(centre, grasp, False, False, f'grasp the {name} handle'),
            keyframe(centre, turned, False, True, 'turn it a quarter turn'),
            keyframe(centre, turned, True, True, 'let go'),
            keyframe(centre + [0, 0, 0.1], turned, True, True, 'lift off'),
        ]


class TurnTap(ChoiceTask):
    """Two variations: left and right handle."""

    name = 'turn_tap'
    choices = SIDES
    template = 'turn {} tap'
    x_range = (0.40, 0.50)  # m, where the tap's centre is drawn
    y_range = (-0.10, 0.10)
    mirror_y = False  # draw y on either side (y_range then positive)

    def build(self, world, variation, rng) -> TurnTapEpisode:
        side = self.check_variation(variation)
        c = world.client
        xy = np.array([rng.uniform(*self.x_range), rng.uniform(*self.y_range)])
        if self.mirror_y and rng.random() < 0.5:
            xy[1] = -xy[1]
        yaw = float(rng.uniform(-0.3, 0.3))
        col, vis = compound_shapes(
            c, [Part(PEDESTAL_HALF, (0, 0, PEDESTAL_HALF[2]), (0.75, 0.75, 0.78, 1))]
        )
        spindle_h = HANDLE_Z - BAR_HALF[2] - 2 * PEDESTAL_HALF[2]
        handle = [
            Part(BAR_HALF, (0, 0, 0), (0.85, 0.1, 0.1, 1) if s == 0 else (0.1, 0.2, 0.85, 1))
            for s in range(2)
        ]
        shapes = [
            compound_shapes(
                c,
                [
                    h,
                    Part(
                        (0.005, 0.005, spindle_h / 2),
                        (0, 0, -BAR_HALF[2] - spindle_h / 2),
                        (0.6, 0.6, 0.6, 1),
                    ),
                ],
            )
            for h in handle
        ]
        body = fixed_base_multibody(
            world,
            (col, vis),
            shapes,
            [[0, SPACING, HANDLE_Z], [0, -SPACING, HANDLE_Z]],
            pb.JOINT_REVOLUTE,
            [0, 0, 1],
            0.05,
            [*xy, 0.0],
            yaw,
        )
        set_joint_limits(world, body, (0, 1), -0.05, TURN + 0.4)
        set_joint_friction(world, body, (0, 1), FRICTION)
        world.add_object(body, grasp_links=(0, 1))
        return TurnTapEpisode(self.name, variation, self.instruction(variation), body, side)


class TurnTapNewPosition(TurnTap):
    """turn_n (Table 6): turn_tap with the tap nearer or farther and off to one side."""

    name = 'turn_n'
    base_task = 'turn_tap'
    x_range = (0.34, 0.56)
    y_range = (0.16, 0.24)
    mirror_y = True
