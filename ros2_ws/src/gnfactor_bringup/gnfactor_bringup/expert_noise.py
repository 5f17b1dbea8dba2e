"""Noise on the scripted expert's approach keyframes, for demonstrations that show recovery.

A policy trained only on the expert's exact poses never sees the arm a few centimetres off
the expert's path, so one small error in its first keyframe compounds: later keyframes learn to
follow the gripper rather than the object (docs/model.md, "The shipped checkpoint").
Shifting the free-space approach keyframes of a demonstration by a random offset (the DART
idea: noise injected into the expert's own motion) puts the arm at slightly wrong places that
the following, unperturbed keyframes then recover from.

The approach keyframes are the leading ones that ignore collisions (free-space moves), up to
the first that does not (the first contact: a grasp, a press). Those targets themselves stay
exact. No ROS here; positions are link_tcp targets in link_base, metres.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

# Mixed into the layout seed so the offsets do not repeat the layout's own random draws.
_STREAM = 0x0A99


def approach_count(keyframes: Sequence[dict]) -> int:
    """Count the leading keyframes with ignore_collisions true (before the first contact)."""
    n = 0
    for kf in keyframes:
        if not kf['ignore_collisions']:
            break
        n += 1
    return n


def approach_rng(seed: int) -> np.random.Generator:
    """Return the offsets' generator of the episode with layout seed `seed` (deterministic)."""
    return np.random.default_rng([int(seed), _STREAM])


def perturb_approach(
    keyframes: Sequence[dict], noise: float, rng: np.random.Generator
) -> tuple[list[dict], list[list[float]]]:
    """Return copies of `keyframes` with each approach keyframe's position shifted, and the shifts.

    Each shift is uniform in [-noise, noise] m on x, y and z of link_base, drawn independently
    per approach keyframe; orientation, gripper and collision flags are unchanged, and so is
    every keyframe from the first contact on. `noise` 0 returns unchanged copies and no shifts.
    ValueError if `noise` is negative or not finite.
    """
    if not np.isfinite(noise) or noise < 0:
        raise ValueError(f'approach noise must be a finite number of metres >= 0, got {noise}')
    out = [dict(kf) for kf in keyframes]
    if noise == 0:
        return out, []
    shifts = []
    for kf in out[: approach_count(out)]:
        shift = rng.uniform(-noise, noise, 3)
        kf['position'] = [float(v) for v in np.asarray(kf['position'], float) + shift]
        shifts.append([round(float(v), 5) for v in shift])
    return out, shifts
