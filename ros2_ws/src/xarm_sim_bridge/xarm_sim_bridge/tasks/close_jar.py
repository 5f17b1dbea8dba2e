"""close_jar: put the lid on the jar of the instructed colour.

Scene: two static jars (upright cylinders) of the instructed colour and of one other colour,
and a beige lid lying flat on the table, at random non-overlapping places. RLBench screws the
lid on; here the lid is placed on the rim (pybullet has no threads), which keeps the task's
language grounding (which jar) and its precision (the lid must sit on a 6 cm rim).
Success: the lid rests on the instructed jar (centre within LID_TOLERANCE of the jar's axis,
bottom on the rim within 1 cm, tilted less than 20 degrees) and the gripper holds nothing.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from .base import (
    COLOUR_NAMES,
    ChoiceTask,
    TaskEpisode,
    add_cylinder,
    body_position,
    pick_and_place,
    rgba,
    sample_layout,
    tool_down,
)

JAR_RADIUS = 0.03  # m
JAR_HEIGHT = 0.10  # m
LID_RADIUS = 0.032  # m: a little wider than the jar, as a lid is
LID_HALF = 0.012  # m, half its thickness
LID_TOLERANCE = 0.015  # m, lid centre to jar axis (xy) for "on the jar"
GRASP_DEPTH = 0.003  # m, grasp point above the lid's centre
PLACE_GAP = 0.006  # m, released this far above resting on the rim
LIFT = 0.25  # m, carrying height of the TCP
LID_RGBA = (0.85, 0.8, 0.65, 1.0)  # not a palette colour: no instruction names it


class CloseJarEpisode(TaskEpisode):
    """The jar bodies (instructed first), the lid body."""

    def __init__(self, task, variation, instruction, jars: list[int], lid: int) -> None:
        super().__init__(task, variation, instruction)
        self.jars, self.lid = jars, lid

    def lid_on(self, world) -> int | None:
        """Return the index in `jars` of the jar the lid rests on, or None."""
        p = body_position(world, self.lid)
        q = pb.getBasePositionAndOrientation(self.lid, physicsClientId=world.client)[1]
        tilt = np.degrees(np.arccos(np.clip(Rotation.from_quat(q).as_matrix()[2, 2], -1, 1)))
        if tilt > 20.0 or abs(p[2] - (JAR_HEIGHT + LID_HALF)) > 0.01:
            return None
        for i, jar in enumerate(self.jars):
            if np.linalg.norm(p[:2] - body_position(world, jar)[:2]) < LID_TOLERANCE:
                return i
        return None

    def success(self, world) -> bool:
        return world.grasped_object is None and self.lid_on(world) == 0

    def state(self, world) -> dict:
        on = self.lid_on(world)
        return {'lid_on': None if on is None else ('instructed' if on == 0 else 'other')}

    def expert_keyframes(self, world):
        lid = body_position(world, self.lid)
        jar = body_position(world, self.jars[0])
        grasp = tool_down(0.0)  # a round lid: any heading; 0 keeps the wrist at home
        z_place = JAR_HEIGHT + LID_HALF + GRASP_DEPTH + PLACE_GAP
        return pick_and_place(
            [lid[0], lid[1], lid[2] + GRASP_DEPTH],
            [jar[0], jar[1], z_place],
            grasp,
            LIFT,
            z_place + 0.08,
            'the lid',
            'the jar',
        )


class CloseJar(ChoiceTask):
    """20 variations: the jar's colour (the paper's palette)."""

    name = 'close_jar'
    choices = COLOUR_NAMES
    template = 'close the {} jar'

    def build(self, world, variation, rng) -> CloseJarEpisode:
        colour = self.choices[self.check_variation(variation)]
        others = [c for c in COLOUR_NAMES if c != colour]
        distractor = others[int(rng.integers(len(others)))]
        # Jars and the lid apart enough for the open fingers around each.
        xy = sample_layout(rng, 3, (0.32, 0.58), (-0.25, 0.25), 0.14)
        jars = [
            add_cylinder(world, JAR_RADIUS, JAR_HEIGHT, (*xy[i], JAR_HEIGHT / 2), rgba(c))
            for i, c in enumerate((colour, distractor))
        ]
        lid = add_cylinder(
            world, LID_RADIUS, 2 * LID_HALF, (*xy[2], LID_HALF), LID_RGBA, 0.05, (-1,)
        )
        return CloseJarEpisode(self.name, variation, self.instruction(variation), jars, lid)
