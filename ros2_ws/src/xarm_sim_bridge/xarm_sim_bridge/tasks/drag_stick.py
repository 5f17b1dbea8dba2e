"""drag_stick: pick up the stick and drag the cube with it onto the target of the colour.

Scene: a 30 cm stick (1.2 cm square, 40 g) lying on the table near the robot, a 4 cm cube out
of comfortable reach, a flat 9 cm target square of the instructed colour 14-18 cm from the
cube towards the robot, and three distractor squares of other colours, at random places and
headings. Success: the cube's centre lies within TARGET_TOLERANCE of the target's centre.
"""

from __future__ import annotations

import numpy as np

from .base import (
    COLOUR_NAMES,
    ChoiceTask,
    TaskEpisode,
    add_box,
    body_position,
    body_yaw,
    keyframe,
    rgba,
    tool_down,
    wrap_heading,
    yaw_rotation,
)

STICK_HALF = (0.15, 0.006, 0.006)  # m
STICK_RGBA = (0.55, 0.35, 0.17, 1.0)  # wood, not a palette colour
CUBE_HALF = 0.02  # m
CUBE_RGBA = (0.3, 0.3, 0.32, 1.0)
TARGET_HALF = 0.045  # m
TARGET_TOLERANCE = 0.035  # m, cube centre to target centre for success
DISTRACTORS = 3
GRASP_OFFSET = 0.07  # m, grasp point from the stick's centre along it
CONTACT_AT = 0.12  # m, the stick's point that drags the cube, from the grasp point
DRAG_HEIGHT = 0.012  # m, the stick's centre above the table while dragging
GRASP_DEPTH = 0.002  # m
DRAG_STEPS = 3


def _free_places(rng, count: int, avoid: list, clearance: float, task: str) -> list[np.ndarray]:
    """`count` table points (xy, m) > clearance from `avoid` and each other (rng: deterministic)."""
    out: list[np.ndarray] = []
    for _ in range(5000):
        if len(out) == count:
            return out
        p = np.array([rng.uniform(0.26, 0.66), rng.uniform(-0.28, 0.28)])
        if all(np.linalg.norm(p - q) > clearance for q in list(avoid) + out):
            out.append(p)
    if len(out) == count:
        return out
    raise RuntimeError(f'{task}: no room for {count} distractors')


class DragStickEpisode(TaskEpisode):
    """The stick, the cube, the target centre (xy, m) and the distractor centres."""

    def __init__(
        self, task, variation, instruction, stick: int, cube: int, target: np.ndarray
    ) -> None:
        super().__init__(task, variation, instruction)
        self.stick, self.cube, self.target = stick, cube, target

    def distance(self, world) -> float:
        """Return the cube centre's xy distance from the target's centre (m)."""
        return float(np.linalg.norm(body_position(world, self.cube)[:2] - self.target))

    def success(self, world) -> bool:
        return self.distance(world) < TARGET_TOLERANCE

    def state(self, world) -> dict:
        return {'distance': round(self.distance(world), 4)}

    def expert_keyframes(self, world):
        stick = body_position(world, self.stick)
        # Tool x along the stick at the commanded heading (tool_down wraps it by half turns);
        # held CONTACT_AT + more of its length lies along +tool x, and turns with the tool.
        yaw_g = wrap_heading(body_yaw(world, self.stick))
        grasp_xy = stick[:2] - np.array([np.cos(yaw_g), np.sin(yaw_g)]) * GRASP_OFFSET
        cube = body_position(world, self.cube)[:2]
        u = (self.target - cube) / np.linalg.norm(self.target - cube)  # the drag direction
        behind = CUBE_HALF + STICK_HALF[1] + 0.012
        best = None
        for side in (1.0, -1.0):
            p = side * np.array([-u[1], u[0]])  # the stick across the drag direction
            yaw_d = float(np.arctan2(p[1], p[0]))
            if (
                abs(wrap_heading(yaw_d) - yaw_d) < 1e-9
            ):  # (one of the two is within tool_down's range)
                start = cube - u * behind - p * CONTACT_AT
                best = (yaw_d, start) if best is None or start[0] < best[1][0] else best
        yaw_d, start = best
        z_grasp = stick[2] + GRASP_DEPTH
        z_drag = DRAG_HEIGHT + GRASP_DEPTH
        end = start + u * (np.linalg.norm(self.target - cube))
        kfs = [
            keyframe([*grasp_xy, z_grasp], tool_down(yaw_g), False, False, 'grasp the stick'),
            keyframe([*grasp_xy, 0.15], tool_down(yaw_g), False, True, 'lift it'),
            keyframe([*start, 0.15], tool_down(yaw_d), False, True, 'hold it behind the cube'),
            keyframe([*start, z_drag], tool_down(yaw_d), False, True, 'lower it to the table'),
        ]
        for k in range(1, DRAG_STEPS + 1):
            p = start + (end - start) * k / DRAG_STEPS
            kfs.append(
                keyframe(
                    [*p, z_drag],
                    tool_down(yaw_d),
                    False,
                    True,
                    f'drag the cube to the target ({k}/{DRAG_STEPS})',
                )
            )
        kfs.append(keyframe([*end, 0.12], tool_down(yaw_d), False, True, 'lift the stick'))
        return kfs


class DragStick(ChoiceTask):
    """20 variations: the target's colour."""

    name = 'drag_stick'
    choices = COLOUR_NAMES
    template = 'use the stick to drag the cube onto the {} target'
    buttons = 0  # distractor buttons (drag_d)

    def build(self, world, variation, rng) -> DragStickEpisode:
        colour = self.choices[self.check_variation(variation)]
        others = [c for c in COLOUR_NAMES if c != colour]
        picks = [others[i] for i in rng.choice(len(others), DISTRACTORS, replace=False)]
        cube = np.array([rng.uniform(0.52, 0.60), rng.uniform(-0.14, 0.14)])
        heading = np.pi + rng.uniform(-0.4, 0.4)  # towards the robot, give or take
        target = cube + rng.uniform(0.14, 0.18) * np.array([np.cos(heading), np.sin(heading)])
        stick_xy = np.array([rng.uniform(0.30, 0.36), -np.sign(cube[1] or 1.0) * 0.2])
        stick_xy[1] += rng.uniform(-0.03, 0.03)
        stick_yaw = float(rng.uniform(-0.4, 0.4))
        # Distractor squares (and drag_d's buttons) away from the cube, the target, the stick.
        # The stick sweeps a band 12 cm either side of the cube's path: keep that clear too.
        across = np.array([-np.sin(heading), np.cos(heading)])
        fixed = [stick_xy + 0.1 * yaw_rotation(stick_yaw) @ [1, 0], stick_xy] + [
            p + side * across * lateral
            for p in (cube, (cube + target) / 2, target)
            for side in (1.0, -1.0)
            for lateral in (0.0, 0.12)
        ]
        # drag_d's buttons stand: they keep clear of the stick's band; the flat squares only of
        # the target, the cube and each other.
        buttons = _free_places(rng, self.buttons, fixed, 0.12, self.name)
        squares = _free_places(rng, DISTRACTORS, [cube, target] + buttons, 0.11, self.name)
        for name, p in zip([colour] + picks, [target] + squares):
            add_box(
                world,
                (TARGET_HALF, TARGET_HALF, 0.0005),
                (*p, 0.0006),
                float(rng.uniform(-0.3, 0.3)),
                rgba(name),
                collision=False,
            )
        self._extra(world, rng, buttons)
        stick = add_box(
            world, STICK_HALF, (*stick_xy, STICK_HALF[2]), stick_yaw, STICK_RGBA, 0.04, (-1,)
        )
        block = add_box(
            world, (CUBE_HALF,) * 3, (*cube, CUBE_HALF), float(rng.uniform(-0.3, 0.3)),
            CUBE_RGBA, mass=0.1,
        )  # fmt: skip
        return DragStickEpisode(
            self.name, variation, self.instruction(variation), stick, block, target
        )

    def _extra(self, world, rng, places) -> None:
        """Add a subclass's distractor objects at `places` (xy, m); none here."""


class DragStickDistractors(DragStick):
    """drag_d (Table 6): drag_stick with two colourful buttons on the table."""

    name = 'drag_d'
    base_task = 'drag_stick'
    buttons = 2

    def _extra(self, world, rng, places) -> None:
        from .push_buttons import _make_button

        for p in places:
            colour = COLOUR_NAMES[int(rng.integers(len(COLOUR_NAMES)))]
            _make_button(world, p, float(rng.uniform(-np.pi / 4, np.pi / 4)), colour)
