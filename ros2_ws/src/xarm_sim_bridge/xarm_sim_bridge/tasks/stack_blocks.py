"""stack_blocks: stack `count` blocks of the instructed colour on the stacking zone.

Scene: four 4.5 cm blocks of the target colour, two distractor blocks of one other colour and a
flat beige square zone (visual only), at random non-overlapping places and headings.
Success: at least `count` target-colour blocks stand on the zone in a column (the k-th lowest at
level k, within LEVEL_TOLERANCE) and the gripper holds nothing.
"""

from __future__ import annotations

import numpy as np

from .base import (
    COLOUR_NAMES,
    Task,
    TaskEpisode,
    add_box,
    body_position,
    body_yaw,
    keyframe,
    rgba,
    sample_layout,
    tool_down,
    wrap_heading,
)

COUNTS = (2, 3, 4)
TARGET_BLOCKS = 4
DISTRACTOR_BLOCKS = 2
BLOCK_HALF = 0.0225  # m
ZONE_HALF = 0.045  # m
ZONE_TOLERANCE = 0.03  # m, block centre to zone centre (xy) for "on the zone"
LEVEL_TOLERANCE = 0.012  # m, height error of a level
GRASP_DEPTH = 0.004  # m, grasp point above the block centre
PLACE_GAP = 0.004  # m, released this far above its resting height
LIFT = 0.25  # m, carrying height of the TCP
ZONE_RGBA = (0.85, 0.8, 0.65, 1.0)  # not a palette colour, so no instruction can name it


class StackBlocksEpisode(TaskEpisode):
    """Block bodies of the target colour, distractors, the zone centre (xy m) and count."""

    def __init__(
        self,
        task,
        variation,
        instruction,
        targets: list[int],
        distractors: list[int],
        zone: np.ndarray,
        zone_yaw: float,
        count: int,
    ) -> None:
        super().__init__(task, variation, instruction)
        self.targets = targets
        self.distractors = distractors
        self.zone = zone
        self.zone_yaw = zone_yaw
        self.count = count

    def stacked(self, world) -> int:
        """How many target-colour blocks stand in a proper column on the zone."""
        on_zone = sorted(
            z
            for x, y, z in (body_position(world, b) for b in self.targets)
            if np.hypot(x - self.zone[0], y - self.zone[1]) < ZONE_TOLERANCE
        )
        levels = 0
        for k, z in enumerate(on_zone):
            if abs(z - (BLOCK_HALF + 2 * BLOCK_HALF * k)) > LEVEL_TOLERANCE:
                break
            levels += 1
        return levels

    def success(self, world) -> bool:
        return world.grasped_object is None and self.stacked(world) >= self.count

    def state(self, world) -> dict:
        return {'stacked': self.stacked(world)}

    def _grasp_yaw(self, world, block: int, others: list[np.ndarray]) -> float:
        # Fingers close on a pair of faces; take the pair whose closing axis (tool y) passes
        # farthest from the other blocks, since the open fingers sweep 8 cm along it.
        p = body_position(world, block)[:2]
        best, best_clear = 0.0, -1.0
        for yaw in (body_yaw(world, block), body_yaw(world, block) + np.pi / 2):
            axis = np.array([-np.sin(yaw), np.cos(yaw)])
            clear = min(
                (
                    abs(np.dot(q - p, np.array([np.cos(yaw), np.sin(yaw)])))
                    if abs(np.dot(q - p, axis)) < 0.11
                    else 1.0
                    for q in others
                ),
                default=1.0,
            )
            if clear > best_clear:
                best, best_clear = yaw, clear
        return best

    def expert_keyframes(self, world):
        kfs = []
        # Pick the target blocks nearest the zone first: shorter carries.
        order = sorted(
            self.targets, key=lambda b: np.linalg.norm(body_position(world, b)[:2] - self.zone)
        )[: self.count]
        remaining = [b for b in self.targets + self.distractors]
        for level, block in enumerate(order):
            remaining.remove(block)
            p = body_position(world, block)
            others = [body_position(world, b)[:2] for b in remaining]
            yaw = self._grasp_yaw(world, block, others)
            # The block turns with the gripper; aligning it with the zone keeps the column neat.
            # A cube lines up every quarter turn: take the heading nearest the grasp's, so the
            # wrist hardly turns on the way (a large turn at the far edge of the table led the
            # planner past joint5's limit; bench_expert_success, variation 2 seed 3).
            base = self.zone_yaw + (yaw - body_yaw(world, block))
            place_yaw = min(
                (wrap_heading(base + k * np.pi / 2) for k in range(4)),
                key=lambda y: abs(y - wrap_heading(yaw)),
            )
            grasp = tool_down(yaw)
            place = tool_down(place_yaw)
            z_grasp = p[2] + GRASP_DEPTH
            z_place = BLOCK_HALF + 2 * BLOCK_HALF * level + GRASP_DEPTH + PLACE_GAP
            kfs += [
                keyframe([p[0], p[1], z_grasp], grasp, False, False, f'grasp block {level + 1}'),
                keyframe([p[0], p[1], LIFT], grasp, False, True, 'lift it'),
                keyframe(
                    [*self.zone, z_place], place, True, False, f'place it at level {level + 1}'
                ),
                keyframe([*self.zone, z_place + 0.08], place, True, True, 'retreat upwards'),
            ]
        return kfs


class StackBlocks(Task):
    """20 colours x counts 2, 3, 4 (variation = 3 * colour index + count index)."""

    name = 'stack_blocks'
    keyframe_budget = 20  # the expert takes 4 per block: 16 for 4

    def variation_count(self) -> int:
        return len(COLOUR_NAMES) * len(COUNTS)

    def _decode(self, variation: int) -> tuple[str, int]:
        v = self.check_variation(variation)
        return COLOUR_NAMES[v // len(COUNTS)], COUNTS[v % len(COUNTS)]

    def instruction(self, variation: int) -> str:
        colour, count = self._decode(variation)
        return f'stack {count} {colour} blocks'

    def build(self, world, variation, rng) -> StackBlocksEpisode:
        colour, count = self._decode(variation)
        others = [c for c in COLOUR_NAMES if c != colour]
        distractor = others[int(rng.integers(len(others)))]
        n = TARGET_BLOCKS + DISTRACTOR_BLOCKS
        # The zone needs room for the open fingers around the stack too.
        xy = sample_layout(rng, n + 1, (0.30, 0.58), (-0.27, 0.27), [0.115] * n + [0.14])
        yaws = rng.uniform(-np.pi / 4, np.pi / 4, n + 1)
        zone, zone_yaw = xy[-1], float(yaws[-1])
        add_box(
            world,
            (ZONE_HALF, ZONE_HALF, 0.0005),
            (*zone, 0.0006),
            zone_yaw,
            ZONE_RGBA,
            collision=False,
        )
        bodies = [
            add_box(
                world,
                (BLOCK_HALF,) * 3,
                (*xy[i], BLOCK_HALF),
                float(yaws[i]),
                rgba(colour if i < TARGET_BLOCKS else distractor),
                mass=0.08,
                grasp_links=(-1,),
            )
            for i in range(n)
        ]
        return StackBlocksEpisode(
            self.name,
            variation,
            self.instruction(variation),
            bodies[:TARGET_BLOCKS],
            bodies[TARGET_BLOCKS:],
            zone,
            zone_yaw,
            count,
        )
