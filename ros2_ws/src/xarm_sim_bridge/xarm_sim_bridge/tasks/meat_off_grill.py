"""meat_off_grill: take the chicken or the steak off the grill and put it on the plate.

Scene: a static grill (a dark box, its grate 6 cm above the table) with a chicken piece and a
steak lying end to end on the grate, and a white plate (visual only) on the table beside it,
at a random place and heading. Success: the instructed piece lies on the plate (centre within
PLATE_RADIUS, resting on the table), the other piece is still on the grill, and the gripper
holds nothing.
"""

from __future__ import annotations

import numpy as np

from .base import (
    ChoiceTask,
    TaskEpisode,
    add_box,
    add_cylinder,
    body_position,
    body_yaw,
    pick_and_place,
    sample_layout,
    tool_down,
    yaw_rotation,
)

PIECES = ('chicken', 'steak')
# Half extents (m): both thin slabs the gripper takes across their short side.
HALF = {'chicken': (0.03, 0.018, 0.012), 'steak': (0.035, 0.02, 0.009)}
RGBA = {'chicken': (0.93, 0.78, 0.55, 1.0), 'steak': (0.45, 0.12, 0.1, 1.0)}
GRILL_HALF = (0.09, 0.12, 0.03)  # m: grate top at 0.06
GRILL_RGBA = (0.12, 0.12, 0.12, 1.0)
PLATE_RADIUS = 0.05  # m
GRASP_DEPTH = 0.002  # m, grasp point above the piece's centre
PLACE_GAP = 0.006  # m
LIFT = 0.22  # m, carrying height of the TCP


class MeatOffGrillEpisode(TaskEpisode):
    """The pieces (instructed first), the grill's centre and the plate's (xy, m)."""

    def __init__(
        self, task, variation, instruction, pieces: list[int], grill: np.ndarray, plate: np.ndarray
    ) -> None:
        super().__init__(task, variation, instruction)
        self.pieces, self.grill, self.plate = pieces, grill, plate

    def _on_plate(self, world, body: int) -> bool:
        p = body_position(world, body)
        return bool(np.linalg.norm(p[:2] - self.plate) < PLATE_RADIUS and p[2] < 0.03)

    def _on_grill(self, world, body: int) -> bool:
        p = body_position(world, body)
        local = np.abs(p[:2] - self.grill)
        return bool(p[2] > 2 * GRILL_HALF[2] and local.max() < max(GRILL_HALF[:2]) + 0.02)

    def success(self, world) -> bool:
        return (
            world.grasped_object is None
            and self._on_plate(world, self.pieces[0])
            and self._on_grill(world, self.pieces[1])
        )

    def state(self, world) -> dict:
        return {'on_plate': [self._on_plate(world, b) for b in self.pieces]}

    def expert_keyframes(self, world):
        piece = self.pieces[0]
        p = body_position(world, piece)
        # Fingers close across the short side: tool y along the piece's local y.
        grasp = tool_down(body_yaw(world, piece))
        z_place = p[2] - 2 * GRILL_HALF[2] + GRASP_DEPTH + PLACE_GAP
        return pick_and_place(
            [p[0], p[1], p[2] + GRASP_DEPTH],
            [*self.plate, z_place],
            grasp,
            LIFT,
            z_place + 0.08,
            'it',
            'the plate',
        )


class MeatOffGrill(ChoiceTask):
    """Two variations: which piece."""

    name = 'meat_off_grill'
    choices = PIECES
    template = 'take the {} off the grill'

    def build(self, world, variation, rng) -> MeatOffGrillEpisode:
        which = self.check_variation(variation)
        grill, plate = sample_layout(rng, 2, (0.34, 0.56), (-0.22, 0.22), 0.22)
        yaw = float(rng.uniform(-np.pi / 6, np.pi / 6))
        top = 2 * GRILL_HALF[2]
        add_box(world, GRILL_HALF, (*grill, GRILL_HALF[2]), yaw, GRILL_RGBA)
        add_cylinder(world, PLATE_RADIUS, 0.002, (*plate, 0.001), (0.95, 0.95, 0.95, 1.0))
        # The two pieces end to end along the grill's x, in random order: the open fingers
        # sweep along y, clear of the other piece.
        slots = [-0.05, 0.05] if rng.random() < 0.5 else [0.05, -0.05]
        bodies = {}
        for name, dx in zip(PIECES, slots):
            xy = grill + yaw_rotation(yaw) @ np.array([dx, 0.0])
            h = HALF[name]
            bodies[name] = add_box(
                world, h, (*xy, top + h[2]), yaw, RGBA[name], mass=0.06, grasp_links=(-1,)
            )
        order = [bodies[PIECES[which]], bodies[PIECES[1 - which]]]
        return MeatOffGrillEpisode(
            self.name, variation, self.instruction(variation), order, grill, plate
        )
