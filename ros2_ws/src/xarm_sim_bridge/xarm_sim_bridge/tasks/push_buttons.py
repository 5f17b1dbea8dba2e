"""push_buttons: press 1-3 coloured buttons in the order the instruction gives.

Scene: three buttons (fixed housing + a cap on a sprung prismatic joint), coloured with the
variation's sequence plus distractor colours, at random non-overlapping places. A cap pressed
down past PRESS_DEPTH counts as a press; the episode latches the order of first presses.
Success: the pressed buttons, in order, are exactly the instructed sequence.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pybullet as pb

from .base import (
    COLOUR_NAMES,
    FINGERTIP_BELOW_TCP,
    Part,
    Task,
    TaskEpisode,
    add_cylinder,
    compound_shapes,
    fixed_base_multibody,
    joint_position,
    keyframe,
    rgba,
    sample_layout,
    set_joint_limits,
    tool_down,
)
from .close_jar import JAR_HEIGHT, JAR_RADIUS

VARIATION_SEED = 2023  # the 50 sequences are drawn once from this seed
VARIATIONS = 50
BUTTONS = 3
HOUSING_HALF = (0.03, 0.03, 0.01)  # m
CAP_HALF = (0.02, 0.02, 0.006)  # m
CAP_REST_Z = 2 * HOUSING_HALF[2] + CAP_HALF[2]  # cap centre at rest, m above the table
TRAVEL = 0.012  # m, cap stroke
PRESS_DEPTH = 0.005  # m, counted as pressed beyond this
# m, how deep the expert presses: the whole stroke, as a person bottoms a button out. A
# shallower demonstration (it was 9 mm) leaves the learned press only the 4 mm between it and
# PRESS_DEPTH, a third of a sim50 voxel cell, and act's sub-cell estimate fell short by that.
EXPERT_PRESS = TRAVEL
SPRING_FORCE = 4.0  # N, the cap's return drive


def _draw_sequences() -> list[tuple[str, ...]]:
    rng = np.random.default_rng(VARIATION_SEED)
    sequences: list[tuple[str, ...]] = []
    while len(sequences) < VARIATIONS:
        length = int(rng.integers(1, BUTTONS + 1))
        seq = tuple(COLOUR_NAMES[i] for i in rng.choice(len(COLOUR_NAMES), length, replace=False))
        if seq not in sequences:
            sequences.append(seq)
    return sequences


SEQUENCES: list[tuple[str, ...]] = _draw_sequences()


class PushButtonsEpisode(TaskEpisode):
    """Three buttons; `targets` are the bodies to press, in order."""

    def __init__(
        self, task, variation, instruction, buttons: dict[int, str], targets: list[int]
    ) -> None:
        super().__init__(task, variation, instruction)
        self.buttons = buttons  # body id -> colour
        self.targets = targets
        self.pressed: list[int] = []

    def update(self, world) -> None:
        for body in self.buttons:
            if body not in self.pressed and joint_position(world, body, 0) < -PRESS_DEPTH:
                self.pressed.append(body)

    def success(self, world) -> bool:
        self.update(world)
        return self.pressed == self.targets

    def state(self, world) -> dict:
        return {'pressed': [self.buttons[b] for b in self.pressed]}

    def expert_keyframes(self, world):
        kfs = []
        for i, body in enumerate(self.targets):
            pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)
            yaw = float(pb.getEulerFromQuaternion(orn)[2])
            down = tool_down(yaw)
            top = pos[2] + CAP_REST_Z + CAP_HALF[2]
            press = [pos[0], pos[1], top + FINGERTIP_BELOW_TCP - EXPERT_PRESS]
            above = [pos[0], pos[1], top + 0.06]
            if i == 0:  # close the fingers on the way, so the fingertips press as one pad
                kfs.append(
                    keyframe(
                        [pos[0], pos[1], top + 0.12],
                        down,
                        False,
                        True,
                        'close the gripper above the first button',
                    )
                )
            colour = self.buttons[body]
            kfs.append(keyframe(press, down, False, False, f'press the {colour} button'))
            kfs.append(keyframe(above, down, False, True, f'lift off the {colour} button'))
        return kfs


class PushButtons(Task):
    """50 fixed colour sequences of 1-3 buttons."""

    name = 'push_buttons'
    jars = 0  # distractor jars beside the buttons

    def variation_count(self) -> int:
        return VARIATIONS

    def instruction(self, variation: int) -> str:
        seq = SEQUENCES[self.check_variation(variation)]
        return 'push the ' + ', then the '.join(f'{c} button' for c in seq)

    takes_distractor_pool = True

    def check_counterpart(self, variation: int, pool: Sequence[str]) -> None:
        """ValueError unless (variation, pool) has a counterpart (see `build`).

        It needs a pool, a single-button variation, and a single-button variation for every
        other pool colour, since any of them may be the layout's first distractor.
        """
        if not pool:
            raise ValueError('counterpart episodes need a distractor pool')
        seq = SEQUENCES[self.check_variation(variation)]
        if len(seq) != 1:
            raise ValueError(
                f'counterpart episodes need a single-button variation; variation {variation} '
                f'is {self.instruction(variation)!r}'
            )
        confusable = [c for c in pool if c not in seq]
        if not confusable:
            raise ValueError(
                f'counterpart episodes: the pool {list(pool)} has no colour besides the one '
                f'variation {variation} names'
            )
        missing = [c for c in confusable if single_button_variation(c) is None]
        if missing:
            raise ValueError(
                f'counterpart episodes: no single-button variation names {missing}, so a '
                f'layout whose first distractor is one of them has no counterpart'
            )

    def build(
        self,
        world,
        variation,
        rng,
        distractor_pool: Sequence[str] = (),
        counterpart: bool = False,
    ) -> PushButtonsEpisode:
        """Build the buttons (and push_d's jars); see `distractor_colours` for the colours.

        counterpart (with a pool, after `check_counterpart`): the very scene (variation, rng,
        pool) builds, with the instruction and target swapped to its first distractor, the
        button another instruction names; the variation's own button stays as that
        distractor. A pair of a layout and its counterpart shows one scene with two answers,
        which only the instruction tells apart.
        """
        seq = SEQUENCES[self.check_variation(variation)]
        distractors = distractor_colours(seq, rng, distractor_pool)
        colours = list(seq) + distractors
        order = rng.permutation(BUTTONS)
        xy = sample_layout(rng, BUTTONS + self.jars, (0.32, 0.56), (-0.25, 0.25), 0.11)
        yaws = rng.uniform(-np.pi / 4, np.pi / 4, BUTTONS)
        buttons: dict[int, str] = {}
        by_colour: dict[str, int] = {}
        for slot, k in enumerate(order):
            body = _make_button(world, xy[slot], float(yaws[slot]), colours[k])
            buttons[body] = colours[k]
            by_colour[colours[k]] = body
        for j in range(self.jars):  # distractor jars (push_d), in any palette colour
            colour = COLOUR_NAMES[int(rng.integers(len(COLOUR_NAMES)))]
            add_cylinder(
                world, JAR_RADIUS, JAR_HEIGHT, (*xy[BUTTONS + j], JAR_HEIGHT / 2), rgba(colour)
            )
        if counterpart:
            seq = (distractors[0],)
            variation = single_button_variation(distractors[0])
        return PushButtonsEpisode(
            self.name, variation, self.instruction(variation), buttons, [by_colour[c] for c in seq]
        )


def single_button_variation(colour: str) -> int | None:
    """Return the variation whose instruction is "push the <colour> button", or None."""
    return next((v for v, seq in enumerate(SEQUENCES) if seq == (colour,)), None)


def distractor_colours(
    seq: Sequence[str], rng: np.random.Generator, pool: Sequence[str] = ()
) -> list[str]:
    """Return the BUTTONS - len(seq) distractor colours of an episode with sequence `seq`.

    Without a pool, drawn from the palette colours not in `seq`, all equally likely (the task's
    own distribution, the one every evaluation uses). With a pool (collect --distractor-pool),
    the first distractor is drawn from the pool's colours not in `seq`, when there are any, and
    the rest as before from the colours left: each demonstration then shows at least one
    button whose colour another instruction asks for, which is the confusion act makes (it
    presses another trained colour, never an untrained one), and still shows untrained colours.
    """
    others = [c for c in COLOUR_NAMES if c not in seq]
    count = BUTTONS - len(seq)
    confusable = [c for c in dict.fromkeys(pool) if c in others]
    if not pool or not confusable or count == 0:
        return [others[i] for i in rng.choice(len(others), count, replace=False)]
    first = confusable[int(rng.integers(len(confusable)))]
    rest = [c for c in others if c != first]
    return [first] + [rest[i] for i in rng.choice(len(rest), count - 1, replace=False)]


def _make_button(world, xy, yaw: float, colour: str) -> int:
    c = world.client
    col, vis = compound_shapes(
        c, [Part(HOUSING_HALF, (0, 0, HOUSING_HALF[2]), (0.25, 0.25, 0.25, 1))]
    )
    cap_col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=CAP_HALF, physicsClientId=c)
    cap_vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=CAP_HALF, rgbaColor=rgba(colour), physicsClientId=c
    )
    body = fixed_base_multibody(
        world,
        (col, vis),
        [(cap_col, cap_vis)],
        [[0, 0, CAP_REST_Z]],
        pb.JOINT_PRISMATIC,
        [0, 0, 1],
        0.02,
        [xy[0], xy[1], 0.0],
        yaw,
    )
    set_joint_limits(world, body, (0,), -TRAVEL, 0.0)
    # The cap's spring: a position motor back to the rest height with a small force.
    pb.setJointMotorControl2(
        body,
        0,
        pb.POSITION_CONTROL,
        targetPosition=0.0,
        force=SPRING_FORCE,
        positionGain=0.2,
        physicsClientId=c,
    )
    return world.add_object(body, grasp_links=())


class PushButtonsDistractors(PushButtons):
    """push_d (Table 6): push_buttons with two colourful jars among the buttons."""

    name = 'push_d'
    base_task = 'push_buttons'
    jars = 2
