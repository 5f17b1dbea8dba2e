"""The kitchen tasks: the real robot's tasks in two simulated kitchens (no ROS).

Scenes (`KITCHENS`): `compact` and `wide` differ in size and layout. Each is a counter (the
table top, z = 0, with a low backsplash at its far edge) holding
- a stove: a hob with two (compact) or four (wide) burners;
- a countertop oven with a side-hinged door (a revolute joint about z with friction, hinged on
  the side nearer the robot) and a vertical bar handle at its free edge;
- a faucet over a sink: a column with a spout on a revolute joint about z (with friction);
- a teapot, a free body the gripper takes by its lid knob (on a burner unless the task moves it).
Every fixture is shifted by a few centimetres per episode (seeded). With distractors, three of a
mug, a bottle, a cutting board and a pan stand in the kitchen's free spots (static).

Tasks (variation = kitchen x distractors: 0 compact, 1 compact + distractors, 2 wide,
3 wide + distractors):
- kitchen_oven, "open the oven door": success when the door is open by >= OVEN_OPENED rad.
- kitchen_faucet, "turn the faucet back to the centre": the spout starts turned 0.5-0.9 rad to
  either side; success when it is within FAUCET_CENTRED rad of the centre and let go.
- kitchen_teapot, "put the teapot on the stove": the teapot starts at a random place and
  heading on the counter; success when it stands upright (< TEAPOT_TILT) on the hob within
  BURNER_TOLERANCE of a burner's centre and the gripper holds nothing.
The gripper holds the oven handle, the spout and the teapot through the sim's grasp constraint
(SimWorld.add_object grasp_links), so the experts move the held point along the joint's arc
with the orientation turned with it. Frames: link_base, metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from .base import (
    Part,
    Task,
    TaskEpisode,
    add_box,
    add_cylinder,
    body_position,
    body_yaw,
    compound_shapes,
    fixed_base_multibody,
    joint_position,
    keyframe,
    pick_and_place,
    quat_yaw,
    set_joint_friction,
    set_joint_limits,
    tool_down,
    yaw_rotation,
)

# The oven (m): body depth (into it), width, inner height; feet; door; handle.
OVEN_FEET = 0.02
OVEN_WALL = 0.01
DOOR_T = 0.015  # door thickness
HANDLE_INSET = 0.06  # handle bar centre from the door's free edge
HANDLE_HALF_LENGTH = 0.04
HANDLE_ABOVE_TOP = 0.03  # handle bar centre above the door's top edge
OVEN_OPEN = 1.05  # rad, how far the expert opens the door
OVEN_OPENED = 0.85  # rad, success threshold
OVEN_STEP = 0.2  # rad, arc step between the expert's keyframes
DOOR_FRICTION = 0.6  # N m
# The faucet (m): column height (spout centre line), spout bar, grasp point from the axis.
FAUCET_HEIGHT = 0.16
SPOUT_HALF = 0.011
FAUCET_START = (0.5, 0.9)  # rad, |initial turn| range
FAUCET_CENTRED = 0.12  # rad, success threshold
FAUCET_STEP = 0.22  # rad, arc step between the expert's keyframes
FAUCET_FRICTION = 0.3  # N m
# The teapot (m, kg): body cylinder, lid knob on top; origin at the bottom centre + TEAPOT_COM.
TEAPOT_RADIUS = 0.05
TEAPOT_HEIGHT = 0.085
KNOB_RADIUS = 0.012
KNOB_HEIGHT = 0.03
TEAPOT_COM = 0.035  # origin (= centre of mass) above the bottom: a low, stable pot
TEAPOT_MASS = 0.25
TEAPOT_TILT = 15.0  # deg, success: upright within this
BURNER_TOLERANCE = 0.04  # m, teapot centre to burner centre
STOVE_TOP = 0.02  # m, hob height
LIFT = 0.26  # m, carrying height of the TCP
PLACE_GAP = 0.006  # m, released this far above resting
JITTER = 0.015  # m, per-episode shift of each fixture

STEEL = (0.7, 0.7, 0.72, 1.0)
DARK = (0.12, 0.12, 0.13, 1.0)
METAL = (0.25, 0.25, 0.27, 1.0)


@dataclass(frozen=True)
class Kitchen:
    """One kitchen's layout (m, rad, link_base). Every xy is a fixture's nominal centre."""

    name: str
    counter: tuple[float, float, float, float]  # x0, x1, y0, y1 of the counter top
    counter_rgba: tuple[float, float, float, float]
    oven: tuple[float, float]
    oven_size: tuple[float, float, float]  # depth, width, inner height
    oven_yaw: float  # heading of the oven's inward axis (from the door into it)
    stove: tuple[float, float]
    stove_half: tuple[float, float]
    burners: tuple[tuple[float, float], ...]  # burner centres in the hob's frame
    faucet: tuple[float, float]
    spout_reach: float  # axis to spout tip
    teapot_region: tuple[float, float, float, float]  # x0, x1, y0, y1 (kitchen_teapot start)
    distractor_slots: tuple[tuple[float, float, float, float], ...]  # x0, x1, y0, y1 each


KITCHENS: tuple[Kitchen, ...] = (
    Kitchen(
        name='compact',
        counter=(0.15, 0.86, -0.50, 0.50),
        counter_rgba=(0.62, 0.62, 0.60, 1.0),
        oven=(0.43, 0.33),
        oven_size=(0.20, 0.26, 0.20),
        oven_yaw=np.pi / 2,
        stove=(0.42, -0.32),
        stove_half=(0.11, 0.15),
        burners=((0.0, 0.075), (0.0, -0.075)),
        faucet=(0.66, 0.0),
        spout_reach=0.12,
        teapot_region=(0.32, 0.44, -0.10, 0.06),
        distractor_slots=(
            (0.74, 0.82, 0.12, 0.22),
            (0.74, 0.82, -0.22, -0.12),
            (0.58, 0.66, -0.30, -0.22),
        ),
    ),
    Kitchen(
        name='wide',
        counter=(0.15, 0.88, -0.62, 0.62),
        counter_rgba=(0.72, 0.58, 0.42, 1.0),
        oven=(0.44, -0.35),
        oven_size=(0.22, 0.28, 0.22),
        oven_yaw=-np.pi / 2,
        stove=(0.40, 0.38),
        stove_half=(0.13, 0.17),
        burners=((0.06, 0.085), (0.06, -0.085), (-0.06, 0.085), (-0.06, -0.085)),
        faucet=(0.67, 0.04),
        spout_reach=0.14,
        teapot_region=(0.32, 0.44, -0.06, 0.12),
        distractor_slots=(
            (0.74, 0.82, -0.22, -0.12),
            (0.74, 0.82, 0.12, 0.22),
            (0.62, 0.70, -0.28, -0.22),
        ),
    ),
)


def _jitter(rng: np.random.Generator, xy) -> np.ndarray:
    return np.asarray(xy, float) + rng.uniform(-JITTER, JITTER, 2)


@dataclass
class KitchenScene:
    """The bodies and key places of one built kitchen (m, link_base)."""

    kitchen: Kitchen
    oven: int  # the oven body; its joint 0 is the door (+ opens)
    door_axis_sign: float  # +1: the door opens counter-clockwise seen from above
    handle_in_door: np.ndarray  # the handle bar's centre in the door link's frame (m)
    faucet: int  # the faucet body; its joint 0 turns the spout
    faucet_heading: float  # the spout's heading at joint angle 0 (rad)
    teapot: int
    burners: np.ndarray  # (n, 2) burner centres in link_base
    stove_centre: np.ndarray
    stove_yaw: float
    distractors: list[int]


def build_kitchen(
    world, kitchen: Kitchen, distractors: bool, rng: np.random.Generator, teapot_on_stove: bool
) -> KitchenScene:
    """Add one kitchen to `world`; the teapot on a random burner, or for the caller to place."""
    x0, x1, y0, y1 = kitchen.counter
    # The counter top (visual only: the table is the surface) and a low backsplash.
    add_box(
        world,
        ((x1 - x0) / 2, (y1 - y0) / 2, 0.0005),
        ((x0 + x1) / 2, (y0 + y1) / 2, 0.0005),
        0.0,
        kitchen.counter_rgba,
        collision=False,
    )
    add_box(world, (0.01, (y1 - y0) / 2, 0.04), (x1 + 0.01, (y0 + y1) / 2, 0.04), 0.0, STEEL)
    stove = _jitter(rng, kitchen.stove)
    stove_yaw = float(rng.uniform(-0.05, 0.05))
    _add_stove(world, kitchen, stove, stove_yaw)
    burners = np.array([stove + yaw_rotation(stove_yaw) @ np.asarray(b) for b in kitchen.burners])
    oven, axis_sign, handle = _build_oven(world, kitchen, rng)
    faucet, heading = _build_faucet(world, kitchen, rng)
    teapot = _add_teapot(world)
    if teapot_on_stove:
        place_teapot(
            world,
            teapot,
            burners[int(rng.integers(len(burners)))],
            rng.uniform(-np.pi, np.pi),
            STOVE_TOP,
        )
    extras = _add_distractors(world, kitchen, rng) if distractors else []
    return KitchenScene(
        kitchen, oven, axis_sign, handle, faucet, heading, teapot, burners, stove, stove_yaw, extras
    )


def _add_stove(world, kitchen: Kitchen, centre: np.ndarray, yaw: float) -> int:
    """Add the hob (one static body: a dark slab with its burner rings drawn on top)."""
    c = world.client
    half = [*kitchen.stove_half, STOVE_TOP / 2]
    n = len(kitchen.burners)
    kinds = [pb.GEOM_BOX] + [pb.GEOM_CYLINDER] * n
    vis = pb.createVisualShapeArray(
        kinds,
        halfExtents=[half] + [[0, 0, 0]] * n,
        radii=[0.0] + [0.045] * n,
        lengths=[0.0] + [0.002] * n,
        visualFramePositions=[[0, 0, 0]] + [[*b, STOVE_TOP / 2 + 0.001] for b in kitchen.burners],
        rgbaColors=[list(DARK)] + [[0.45, 0.1, 0.08, 1.0]] * n,
        physicsClientId=c,
    )
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
    body = pb.createMultiBody(
        0, col, vis, [*centre, STOVE_TOP / 2], quat_yaw(yaw), physicsClientId=c
    )
    return world.add_object(body, grasp_links=())


def _build_oven(world, kitchen: Kitchen, rng: np.random.Generator) -> tuple[int, float, np.ndarray]:
    """Add the oven; return its body (joint 0: the door), opening turn sign, handle (m).

    The sign is that of the door's opening turn about world z; the handle is the bar's centre
    in the door link's frame.
    """
    depth, width, height = kitchen.oven_size
    xy = _jitter(rng, kitchen.oven)
    yaw = kitchen.oven_yaw + float(rng.uniform(-0.04, 0.04))
    d, w, top = depth / 2, width / 2, OVEN_FEET + height
    shell = [
        Part((d - 0.02, w - 0.02, OVEN_FEET / 2), (0, 0, OVEN_FEET / 2), DARK),
        Part((d, w, OVEN_WALL / 2), (0, 0, OVEN_FEET + OVEN_WALL / 2), STEEL),
        Part((d, w, OVEN_WALL / 2), (0, 0, top - OVEN_WALL / 2), STEEL),
        Part((OVEN_WALL / 2, w, height / 2), (d - OVEN_WALL / 2, 0, OVEN_FEET + height / 2), STEEL),
        Part((d, OVEN_WALL / 2, height / 2), (0, w - OVEN_WALL / 2, OVEN_FEET + height / 2), STEEL),
        Part(
            (d, OVEN_WALL / 2, height / 2), (0, -w + OVEN_WALL / 2, OVEN_FEET + height / 2), STEEL
        ),
    ]
    # Hinge on the side nearer the robot's base: the free edge, with the handle, is then the
    # far one, and the door swings open towards the middle of the counter.
    side = np.array([-np.sin(yaw), np.cos(yaw)])  # the oven's +y in link_base
    hinge_sign = -1.0 if np.dot(xy + side * w, xy) > np.dot(xy - side * w, xy) else 1.0
    # Opening turns the free edge outwards (-x): about -z for a hinge at +y, about +z at -y.
    axis_sign = -hinge_sign
    free = -hinge_sign  # the door extends from the hinge towards this side of y
    half_h = height / 2 - 0.004
    # A bar on posts along the door's top edge, near its free edge, taken from above (a handle
    # on the door's face would put the far finger of a top-down grasp inside the door).
    handle = np.array([0.0, free * (width - HANDLE_INSET), half_h + HANDLE_ABOVE_TOP])
    door = [
        Part((DOOR_T / 2, w - 0.002, half_h), (0, free * w, 0), STEEL),
        Part((0.001, w * 0.55, half_h * 0.6), (-DOOR_T / 2 - 0.001, free * (w - 0.01), 0), DARK),
        Part((0.0075, HANDLE_HALF_LENGTH, 0.0075), tuple(handle), METAL),
    ]
    for dy in (-1, 1):
        post = HANDLE_ABOVE_TOP / 2
        door.append(
            Part(
                (0.004, 0.005, post),
                (0.0, handle[1] + dy * (HANDLE_HALF_LENGTH - 0.006), half_h + post),
                METAL,
            )
        )
    hinge = [-d - DOOR_T / 2, hinge_sign * w, OVEN_FEET + height / 2]
    body = _hinged_body(
        world, shell, door, hinge, axis_sign, 0.4, xy, yaw, (-0.02, 1.6), DOOR_FRICTION
    )
    return body, axis_sign, handle


def _hinged_body(
    world,
    base: list,
    link: list,
    joint_at: list,
    axis_sign: float,
    link_mass: float,
    xy,
    yaw: float,
    limits: tuple[float, float],
    friction: float,
) -> int:
    """Add a static body (`base` parts) with one graspable link on a revolute joint about z.

    joint_at: the joint in the base frame (m); the link's parts are in the joint's frame;
    limits in rad, friction in N m.
    """
    c = world.client
    body = fixed_base_multibody(
        world,
        compound_shapes(c, base),
        [compound_shapes(c, link)],
        [joint_at],
        pb.JOINT_REVOLUTE,
        [0, 0, axis_sign],
        link_mass,
        [*xy, 0.0],
        yaw,
    )
    set_joint_limits(world, body, (0,), *limits)
    set_joint_friction(world, body, (0,), friction)
    world.add_object(body, grasp_links=(0,))
    return body


def _build_faucet(world, kitchen: Kitchen, rng: np.random.Generator) -> tuple[int, float]:
    """Add the faucet; return its body (joint 0: the spout, 0 = centred) and the spout's heading."""
    xy = _jitter(rng, kitchen.faucet)
    heading = float(np.arctan2(-xy[1], -xy[0]))  # the centred spout points at the robot
    reach = kitchen.spout_reach
    # The sink under the spout (visual).
    sink_centre = xy + np.array([np.cos(heading), np.sin(heading)]) * reach * 0.6
    add_box(
        world,
        (0.09, 0.12, 0.001),
        (*sink_centre, 0.0015),
        heading,
        (0.5, 0.52, 0.55, 1.0),
        collision=False,
    )
    column = [
        Part(
            (0.02, 0.02, (FAUCET_HEIGHT - SPOUT_HALF) / 2),
            (0, 0, (FAUCET_HEIGHT - SPOUT_HALF) / 2),
            STEEL,
        )
    ]
    spout = [
        Part((reach / 2, SPOUT_HALF, SPOUT_HALF), (reach / 2, 0, 0), STEEL),
        Part((SPOUT_HALF, SPOUT_HALF, 0.02), (reach - SPOUT_HALF, 0, -0.02), STEEL),
        Part((0.02, 0.02, 0.01), (0, 0, SPOUT_HALF + 0.01), STEEL),  # the swivel cap
    ]
    body = _hinged_body(
        world,
        column,
        spout,
        [0, 0, FAUCET_HEIGHT],
        1.0,
        0.1,
        xy,
        heading,
        (-1.3, 1.3),
        FAUCET_FRICTION,
    )
    return body, heading


def _primitive_shapes(c: int, kinds, radii, lengths, halves, centres, colours) -> tuple[int, int]:
    """(collision, visual) shape ids of primitives (pb.GEOM_*) rigidly joined in one link (m)."""
    geometry = dict(radii=radii, lengths=lengths, halfExtents=halves, physicsClientId=c)
    col = pb.createCollisionShapeArray(kinds, collisionFramePositions=centres, **geometry)
    vis = pb.createVisualShapeArray(
        kinds, visualFramePositions=centres, rgbaColors=colours, **geometry
    )
    return col, vis


def _add_teapot(world) -> int:
    """Add a teapot (body, lid knob, spout, handle; origin TEAPOT_COM above its bottom)."""
    c = world.client
    zb = -TEAPOT_COM  # the bottom in the body frame
    kinds = [pb.GEOM_CYLINDER, pb.GEOM_CYLINDER, pb.GEOM_BOX, pb.GEOM_BOX]
    radii = [TEAPOT_RADIUS, KNOB_RADIUS, 0, 0]
    lengths = [TEAPOT_HEIGHT, KNOB_HEIGHT, 0, 0]
    halves = [[0, 0, 0], [0, 0, 0], [0.03, 0.009, 0.009], [0.012, 0.007, 0.028]]
    centres = [
        [0, 0, zb + TEAPOT_HEIGHT / 2],
        [0, 0, zb + TEAPOT_HEIGHT + KNOB_HEIGHT / 2],
        [TEAPOT_RADIUS + 0.022, 0, zb + 0.06],
        [-TEAPOT_RADIUS - 0.01, 0, zb + 0.045],
    ]
    colours = [
        [0.85, 0.82, 0.74, 1],
        [0.3, 0.25, 0.2, 1],
        [0.85, 0.82, 0.74, 1],
        [0.3, 0.25, 0.2, 1],
    ]
    col, vis = _primitive_shapes(c, kinds, radii, lengths, halves, centres, colours)
    body = pb.createMultiBody(TEAPOT_MASS, col, vis, [0, 0, 1.0], physicsClientId=c)
    pb.changeDynamics(body, -1, lateralFriction=0.9, spinningFriction=0.002, physicsClientId=c)
    return world.add_object(body, grasp_links=(-1,))


def place_teapot(world, teapot: int, xy, yaw: float, surface: float) -> None:
    """Stand the teapot upright at `xy` (m), heading `yaw` (rad), on a surface at `surface` m."""
    pb.resetBasePositionAndOrientation(
        teapot,
        [float(xy[0]), float(xy[1]), surface + TEAPOT_COM + 0.001],
        Rotation.from_euler('z', yaw).as_quat().tolist(),
        physicsClientId=world.client,
    )


def _add_distractors(world, kitchen: Kitchen, rng: np.random.Generator) -> list[int]:
    """Three of a mug, a bottle, a cutting board and a pan, one per free slot (static)."""
    kinds = rng.permutation(4)[: len(kitchen.distractor_slots)]
    bodies = []
    for kind, (x0, x1, y0, y1) in zip(kinds, kitchen.distractor_slots):
        xy = (rng.uniform(x0, x1), rng.uniform(y0, y1))
        if kind == 0:  # mug
            bodies.append(add_cylinder(world, 0.035, 0.09, (*xy, 0.045), (0.2, 0.35, 0.7, 1)))
        elif kind == 1:  # bottle
            bodies.append(add_cylinder(world, 0.03, 0.2, (*xy, 0.1), (0.15, 0.5, 0.25, 1)))
        elif kind == 2:  # cutting board
            yaw = float(rng.uniform(-np.pi, np.pi))
            bodies.append(
                add_box(world, (0.1, 0.07, 0.008), (*xy, 0.008), yaw, (0.8, 0.65, 0.4, 1))
            )
        else:  # pan
            bodies.append(add_cylinder(world, 0.07, 0.03, (*xy, 0.015), (0.15, 0.15, 0.15, 1)))
    return bodies


def _tilt_deg(world, body: int) -> float:
    q = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)[1]
    return float(np.degrees(np.arccos(np.clip(Rotation.from_quat(q).as_matrix()[2, 2], -1, 1))))


def _link_pose(world, body: int, link: int) -> tuple[np.ndarray, Rotation]:
    s = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=world.client)
    return np.array(s[4]), Rotation.from_quat(s[5])


def arc_keyframes(
    centre: np.ndarray,
    start: np.ndarray,
    grasp: Rotation,
    angles: np.ndarray,
    what: str,
) -> list:
    """Keyframes that carry a held point from `start` about the vertical axis through `centre`.

    `angles`: the turns (rad, counter-clockwise seen from above) of each keyframe from the start;
    the tool turns with the held link, so the grasp constraint is never strained. Positions m,
    link_base.
    """
    frames = []
    for a in angles:
        turn = Rotation.from_euler('z', a)
        p = centre + turn.apply(start - centre)
        frames.append(keyframe(p, turn * grasp, False, True, what))
    return frames


class KitchenEpisode(TaskEpisode):
    """One kitchen episode: the scene and the task's own start state."""

    def __init__(self, task, variation, instruction, scene: KitchenScene) -> None:
        super().__init__(task, variation, instruction)
        self.scene = scene

    def door_angle(self, world) -> float:
        """How far the oven door is open (rad, >= 0 opening)."""
        return joint_position(world, self.scene.oven, 0)

    def faucet_angle(self, world) -> float:
        """Return the spout's turn from the centre (rad, counter-clockwise seen from above)."""
        return joint_position(world, self.scene.faucet, 0)

    def teapot_on_burner(self, world) -> int | None:
        """Return the burner the teapot stands on upright, or None."""
        p = body_position(world, self.scene.teapot)
        if _tilt_deg(world, self.scene.teapot) > TEAPOT_TILT:
            return None
        if abs(p[2] - TEAPOT_COM - STOVE_TOP) > 0.01:
            return None
        d = np.linalg.norm(self.scene.burners - p[:2], axis=1)
        return int(np.argmin(d)) if d.min() < BURNER_TOLERANCE else None

    def state(self, world) -> dict:
        return {
            'kitchen': self.scene.kitchen.name,
            'door_angle': round(self.door_angle(world), 3),
            'faucet_angle': round(self.faucet_angle(world), 3),
            'teapot_on_burner': self.teapot_on_burner(world),
        }


class OvenEpisode(KitchenEpisode):
    """kitchen_oven: open the door."""

    def success(self, world) -> bool:
        return self.door_angle(world) >= OVEN_OPENED

    def expert_keyframes(self, world):
        s = self.scene
        hinge, door = _link_pose(world, s.oven, 0)  # the door link's frame is on the hinge
        handle = hinge + door.apply(s.handle_in_door)
        # From above, fingers closing across the bar (along the door's normal).
        grasp = tool_down(body_yaw(world, s.oven) + np.pi / 2)
        steps = int(np.ceil(OVEN_OPEN / OVEN_STEP))
        angles = s.door_axis_sign * np.linspace(OVEN_OPEN / steps, OVEN_OPEN, steps)
        arc = arc_keyframes(hinge, handle, grasp, angles, 'pull the oven door open')
        end, rot = arc[-1].position, Rotation.from_quat(arc[-1].quaternion)
        return [
            keyframe(handle, grasp, False, False, 'grasp the oven handle'),
            *arc,
            keyframe(end, rot, True, True, 'let go'),
            keyframe(end + [0, 0, 0.08], rot, True, True, 'lift off'),
        ]


class FaucetEpisode(KitchenEpisode):
    """kitchen_faucet: turn the spout back to the centre."""

    def success(self, world) -> bool:
        return world.grasped_object is None and abs(self.faucet_angle(world)) <= FAUCET_CENTRED

    def expert_keyframes(self, world):
        s = self.scene
        axis, _ = _link_pose(world, s.faucet, 0)
        theta = self.faucet_angle(world)
        heading = s.faucet_heading + theta
        r = s.kitchen.spout_reach - 0.045  # on the bar, fingers clear of the downturned tip
        grip = axis + np.array([np.cos(heading), np.sin(heading), 0.0]) * r
        grasp = tool_down(heading)  # fingers close across the bar
        steps = max(1, int(np.ceil(abs(theta) / FAUCET_STEP)))
        angles = np.linspace(-theta / steps, -theta, steps)
        arc = arc_keyframes(axis, grip, grasp, angles, 'turn the spout towards the centre')
        last = arc[-1]
        rot = Rotation.from_quat(last.quaternion)
        # Straight down onto the bar from 5 cm above (ignore_collisions): the motion node's
        # 10 cm approach pre-pose would be out of reach at the far side of the counter.
        return [
            keyframe(grip + [0, 0, 0.05], grasp, True, True, 'above the spout'),
            keyframe(grip, grasp, False, True, 'grasp the spout'),
            *arc,
            keyframe(last.position, rot, True, True, 'let go'),
            keyframe(last.position + [0, 0, 0.08], rot, True, True, 'lift off'),
        ]


class TeapotEpisode(KitchenEpisode):
    """kitchen_teapot: put the teapot on the stove."""

    def success(self, world) -> bool:
        return world.grasped_object is None and self.teapot_on_burner(world) is not None

    def expert_keyframes(self, world):
        s = self.scene
        p = body_position(world, s.teapot)
        # Fingers close across the knob along the pot's y: clear of its spout and handle.
        grasp = tool_down(body_yaw(world, s.teapot))
        knob = TEAPOT_HEIGHT + KNOB_HEIGHT / 2 - TEAPOT_COM  # knob centre above the origin
        burner = s.burners[int(np.argmin(np.linalg.norm(s.burners - p[:2], axis=1)))]
        z_place = STOVE_TOP + TEAPOT_COM + knob + PLACE_GAP
        return pick_and_place(
            [p[0], p[1], p[2] + knob],
            [*burner, z_place],
            grasp,
            LIFT,
            z_place + 0.08,
            'the teapot by its lid knob',
            'the nearest burner',
        )


class KitchenTask(Task):
    """Four variations: kitchen (compact, wide) x distractors (without, with)."""

    instruction_text = ''
    keyframe_budget = 12

    def variation_count(self) -> int:
        return 2 * len(KITCHENS)

    def instruction(self, variation: int) -> str:
        self.check_variation(variation)
        return self.instruction_text

    def _scene(self, world, variation, rng, teapot_on_stove=True) -> KitchenScene:
        v = self.check_variation(variation)
        return build_kitchen(world, KITCHENS[v // 2], bool(v % 2), rng, teapot_on_stove)


class KitchenOven(KitchenTask):
    """kitchen_oven: "open the oven door"."""

    name = 'kitchen_oven'
    instruction_text = 'open the oven door'

    def build(self, world, variation, rng) -> OvenEpisode:
        scene = self._scene(world, variation, rng)
        return OvenEpisode(self.name, variation, self.instruction_text, scene)


class KitchenFaucet(KitchenTask):
    """kitchen_faucet: "turn the faucet back to the centre" (it starts turned to either side)."""

    name = 'kitchen_faucet'
    instruction_text = 'turn the faucet back to the centre'

    def build(self, world, variation, rng) -> FaucetEpisode:
        scene = self._scene(world, variation, rng)
        turn = float(rng.uniform(*FAUCET_START) * rng.choice([-1.0, 1.0]))
        pb.resetJointState(scene.faucet, 0, turn, physicsClientId=world.client)
        return FaucetEpisode(self.name, variation, self.instruction_text, scene)


class KitchenTeapot(KitchenTask):
    """kitchen_teapot: "put the teapot on the stove" (it starts anywhere on the counter)."""

    name = 'kitchen_teapot'
    instruction_text = 'put the teapot on the stove'

    def build(self, world, variation, rng) -> TeapotEpisode:
        scene = self._scene(world, variation, rng, teapot_on_stove=False)
        x0, x1, y0, y1 = scene.kitchen.teapot_region
        place_teapot(
            world,
            scene.teapot,
            (rng.uniform(x0, x1), rng.uniform(y0, y1)),
            float(rng.uniform(-np.pi, np.pi)),
            0.0,
        )
        return TeapotEpisode(self.name, variation, self.instruction_text, scene)
