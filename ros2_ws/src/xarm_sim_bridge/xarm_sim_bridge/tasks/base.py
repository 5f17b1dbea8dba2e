"""Task API and helpers every task shares: palette, bodies, layout sampling, tool poses (no ROS).

Frames and units: every position is in link_base (= the pybullet world; the table top is z = 0),
metres; angles radians; quaternions xyzw. The robot faces +x; "left" is +y.

A Task is stateless (one instance per task in the registry). `Task.build` adds the bodies of one
episode to a SimWorld and returns a TaskEpisode, which holds that episode's bodies and state
(e.g. the order buttons were pressed in), answers `success(world)` from the simulator state and
plans the scripted expert's keyframes from it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

# The paper's 20-colour palette (RLBench colors), RGB in [0, 1].
COLOURS: dict[str, tuple[float, float, float]] = {
    'red': (1.0, 0.0, 0.0),
    'maroon': (0.5, 0.0, 0.0),
    'lime': (0.0, 1.0, 0.0),
    'green': (0.0, 0.5, 0.0),
    'blue': (0.0, 0.0, 1.0),
    'navy': (0.0, 0.0, 0.5),
    'yellow': (1.0, 1.0, 0.0),
    'cyan': (0.0, 1.0, 1.0),
    'magenta': (1.0, 0.0, 1.0),
    'silver': (0.75, 0.75, 0.75),
    'gray': (0.5, 0.5, 0.5),
    'orange': (1.0, 0.5, 0.0),
    'olive': (0.5, 0.5, 0.0),
    'purple': (0.5, 0.0, 0.5),
    'teal': (0.0, 0.5, 0.5),
    'azure': (0.0, 0.5, 1.0),
    'violet': (0.5, 0.0, 1.0),
    'rose': (1.0, 0.0, 0.5),
    'black': (0.0, 0.0, 0.0),
    'white': (1.0, 1.0, 1.0),
}
COLOUR_NAMES: tuple[str, ...] = tuple(COLOURS)

# link_tcp with tool z pointing down at the table (the gripper's closing axis is world y).
TOOL_DOWN = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
# Closed fingertips reach this far beyond link_tcp along tool z (measured in the sim), m.
FINGERTIP_BELOW_TCP = 0.006
# The closed fingers' outer faces lie this far from link_tcp along tool x, m.
FINGER_HALF_THICKNESS = 0.019


def rgba(colour: str, alpha: float = 1.0) -> list[float]:
    """RGBA of a palette colour name; raises KeyError naming the palette if unknown."""
    if colour not in COLOURS:
        raise KeyError(f'colour {colour!r} is not in the palette {list(COLOURS)}')
    return [*COLOURS[colour], alpha]


@dataclass
class ExpertKeyframe:
    """One expert keyframe: link_tcp target in link_base (m, quaternion xyzw) and the two flags."""

    position: np.ndarray
    quaternion: np.ndarray
    gripper_open: bool
    ignore_collisions: bool
    label: str = ''  # what the keyframe does, for logs and docs

    def as_dict(self) -> dict:
        """JSON-friendly form (lists of floats, bools)."""
        return {
            'position': [float(v) for v in self.position],
            'quaternion': [float(v) for v in self.quaternion],
            'gripper_open': bool(self.gripper_open),
            'ignore_collisions': bool(self.ignore_collisions),
            'label': self.label,
        }


def keyframe(
    position: Sequence[float],
    rotation: Rotation,
    gripper_open: bool,
    ignore_collisions: bool,
    label: str,
) -> ExpertKeyframe:
    """Make an ExpertKeyframe from a position (m, link_base) and a scipy Rotation of link_tcp."""
    return ExpertKeyframe(
        np.asarray(position, float),
        rotation.as_quat(),
        bool(gripper_open),
        bool(ignore_collisions),
        label,
    )


def wrap_heading(yaw: float) -> float:
    """Return `yaw` moved by half turns into [-pi/2, pi/2) (rad): the tool headings used."""
    return (yaw + np.pi / 2) % np.pi - np.pi / 2


def tool_down(yaw: float) -> Rotation:
    """Tool z down, tool x at heading `yaw` (rad about world z); fingers close along tool y.

    The gripper is symmetric under a half turn about tool z, so the yaw is wrapped into
    [-pi/2, pi/2) (`wrap_heading`) to keep the wrist near its home angle. A held object
    that is not symmetric (a stick, a broom) then points along -tool x when `yaw` was wrapped.
    """
    return Rotation.from_euler('z', wrap_heading(yaw)) * TOOL_DOWN


def pick_and_place(
    grasp: Sequence[float],
    place: Sequence[float],
    rotation: Rotation,
    lift: float,
    retreat: float,
    what: str,
    where: str,
) -> list[ExpertKeyframe]:
    """Return the five keyframes of a pick and place, tool orientation kept throughout.

    grasp / place: link_tcp positions (m, link_base) to close / open the gripper at; lift: the
    carrying height (m); retreat: the height reached after letting go (m). Grasp and release
    approach from above (ignore_collisions off: the motion node comes down along tool z).
    """
    g, p = np.asarray(grasp, float), np.asarray(place, float)
    return [
        keyframe(g, rotation, False, False, f'grasp {what}'),
        keyframe([g[0], g[1], lift], rotation, False, True, 'lift it'),
        keyframe([p[0], p[1], lift], rotation, False, True, f'carry it above {where}'),
        keyframe(p, rotation, True, False, f'put it on {where}'),
        keyframe([p[0], p[1], retreat], rotation, True, True, 'retreat upwards'),
    ]


def tool_horizontal(heading: float) -> Rotation:
    """Tool z horizontal along `heading` (rad about world z), fingers closing horizontally.

    Tool x points up, so the closing axis (tool y) is horizontal and the gripper is thin
    vertically, which keeps it clear of the table at low handles.
    """
    z = np.array([np.cos(heading), np.sin(heading), 0.0])
    x = np.array([0.0, 0.0, 1.0])
    return Rotation.from_matrix(np.column_stack([x, np.cross(z, x), z]))


def yaw_rotation(yaw: float) -> np.ndarray:
    """2x2 rotation matrix of `yaw` rad (planar frames of objects on the table)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def quat_yaw(yaw: float) -> list[float]:
    """Quaternion xyzw of a rotation by `yaw` rad about world z."""
    return Rotation.from_euler('z', yaw).as_quat().tolist()


def add_box(
    world,
    half_extents: Sequence[float],
    position: Sequence[float],
    yaw: float,
    colour: Sequence[float],
    mass: float = 0.0,
    collision: bool = True,
    grasp_links: Sequence[int] = (),
) -> int:
    """Add a box body (m, kg) at `position` (link_base), registered with the world; return its id.

    mass 0 = static. collision False = visual only (target markers). grasp_links (-1,) lets
    the gripper pick it up.
    """
    c = world.client
    shape = (
        pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=c)
        if collision
        else -1
    )
    visual = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(colour), physicsClientId=c
    )
    body = pb.createMultiBody(mass, shape, visual, list(position), quat_yaw(yaw), physicsClientId=c)
    if mass > 0:
        pb.changeDynamics(
            body,
            -1,
            lateralFriction=0.8,
            spinningFriction=0.001,
            rollingFriction=0.0,
            physicsClientId=c,
        )
    return world.add_object(body, grasp_links=grasp_links)


def add_cylinder(
    world,
    radius: float,
    height: float,
    position: Sequence[float],
    colour: Sequence[float],
    mass: float = 0.0,
    grasp_links: Sequence[int] = (),
) -> int:
    """Add an upright cylinder (m, kg) centred at `position` (link_base); return its id.

    mass 0 = static; grasp_links (-1,) lets the gripper pick it up.
    """
    c = world.client
    shape = pb.createCollisionShape(
        pb.GEOM_CYLINDER, radius=radius, height=height, physicsClientId=c
    )
    visual = pb.createVisualShape(
        pb.GEOM_CYLINDER, radius=radius, length=height, rgbaColor=list(colour), physicsClientId=c
    )
    body = pb.createMultiBody(mass, shape, visual, list(position), physicsClientId=c)
    if mass > 0:
        pb.changeDynamics(body, -1, lateralFriction=0.8, spinningFriction=0.001, physicsClientId=c)
    return world.add_object(body, grasp_links=grasp_links)


@dataclass
class Part:
    """A box in a compound shape: half extents and centre in its link frame (m)."""

    half: tuple[float, float, float]
    centre: tuple[float, float, float]
    colour: Sequence[float] = (0.8, 0.8, 0.8, 1.0)


def compound_shapes(client: int, parts: Sequence[Part]) -> tuple[int, int]:
    """(collision, visual) shape ids of boxes `parts` rigidly joined in one link."""
    halves = [list(p.half) for p in parts]
    centres = [list(p.centre) for p in parts]
    col = pb.createCollisionShapeArray(
        [pb.GEOM_BOX] * len(parts),
        halfExtents=halves,
        collisionFramePositions=centres,
        physicsClientId=client,
    )
    vis = pb.createVisualShapeArray(
        [pb.GEOM_BOX] * len(parts),
        halfExtents=halves,
        visualFramePositions=centres,
        rgbaColors=[list(p.colour) for p in parts],
        physicsClientId=client,
    )
    return col, vis


def fixed_base_multibody(
    world,
    base: tuple[int, int],
    links: Sequence[tuple[int, int]],
    link_positions: Sequence[Sequence[float]],
    joint_type: int,
    joint_axis: Sequence[float],
    link_mass: float,
    position: Sequence[float],
    yaw: float,
) -> int:
    """Create a static base (collision, visual shapes) with `links` each jointed straight to it.

    Links sit at `link_positions` (m, base frame) with their centre of mass at the link frame
    (so grasp constraints and joint states refer to the same point); all joints share the
    type (pb.JOINT_PRISMATIC / REVOLUTE) and axis (base frame). Not registered with the world.
    """
    n = len(links)
    return pb.createMultiBody(
        0,
        base[0],
        base[1],
        list(position),
        quat_yaw(yaw),
        linkMasses=[link_mass] * n,
        linkCollisionShapeIndices=[s[0] for s in links],
        linkVisualShapeIndices=[s[1] for s in links],
        linkPositions=[list(p) for p in link_positions],
        linkOrientations=[[0, 0, 0, 1]] * n,
        linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
        linkParentIndices=[0] * n,
        linkJointTypes=[joint_type] * n,
        linkJointAxis=[list(joint_axis)] * n,
        physicsClientId=world.client,
    )


def sample_layout(
    rng: np.random.Generator,
    count: int,
    x_range: Sequence[float],
    y_range: Sequence[float],
    min_distance: float | Sequence[float],
    attempts: int = 2000,
) -> np.ndarray:
    """`count` xy points (m, link_base) uniformly in the box, pairwise >= min_distance apart.

    min_distance is one value or one per point (a pair needs the larger of its two values).
    Sequential rejection sampling, deterministic from `rng`; RuntimeError if it does not fit.
    """
    need = np.broadcast_to(np.asarray(min_distance, float), (count,))
    for _ in range(20):
        points: list[np.ndarray] = []
        for i in range(count):
            for _ in range(attempts):
                p = np.array([rng.uniform(*x_range), rng.uniform(*y_range)])
                if all(
                    np.linalg.norm(p - q) >= max(need[i], need[j]) for j, q in enumerate(points)
                ):
                    points.append(p)
                    break
            else:
                break
        if len(points) == count:
            return np.array(points)
    raise RuntimeError(
        f'cannot place {count} objects {min_distance} m apart in x {x_range}, y {y_range}'
    )


def joint_position(world, body: int, joint: int) -> float:
    """Position of joint `joint` of `body` (m or rad)."""
    return float(pb.getJointState(body, joint, physicsClientId=world.client)[0])


def body_position(world, body: int) -> np.ndarray:
    """Return the base position of `body` in link_base (m)."""
    return np.array(pb.getBasePositionAndOrientation(body, physicsClientId=world.client)[0])


def body_yaw(world, body: int) -> float:
    """Heading of `body` about world z (rad)."""
    q = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)[1]
    return float(Rotation.from_quat(q).as_euler('zyx')[0])


def set_joint_friction(world, body: int, joints: Sequence[int], force: float) -> None:
    """Velocity motors with target 0 and a force limit: Coulomb-like joint friction (N or N m)."""
    for j in joints:
        pb.setJointMotorControl2(
            body,
            j,
            pb.VELOCITY_CONTROL,
            targetVelocity=0.0,
            force=force,
            physicsClientId=world.client,
        )


def set_joint_limits(world, body: int, joints: Sequence[int], lower: float, upper: float) -> None:
    """Joint limits (m or rad) of multibody joints made with createMultiBody."""
    for j in joints:
        pb.changeDynamics(
            body, j, jointLowerLimit=lower, jointUpperLimit=upper, physicsClientId=world.client
        )


class TaskEpisode(ABC):
    """One built episode of a task: its bodies, its state, its success check and its expert."""

    def __init__(self, task: str, variation: int, instruction: str) -> None:
        self.task = task
        self.variation = variation
        self.instruction = instruction

    def update(self, world) -> None:
        """Latch events the success check needs; called after every control tick (100 Hz)."""

    @abstractmethod
    def success(self, world) -> bool:
        """Return True if the task is solved in the current simulator state."""

    @abstractmethod
    def expert_keyframes(self, world) -> list[ExpertKeyframe]:
        """Plan the scripted expert's keyframes from the simulator state right after build."""

    def state(self, world) -> dict:
        """Task-specific state for /sim/task_state (JSON-friendly)."""
        return {}


class Task(ABC):
    """A task of the suite: its variations, their instructions, and how to build an episode."""

    name: str = ''
    # A generalisation task (GNFactor Table 6) names the task it varies: it keeps that task's
    # variations and instructions, is evaluated on checkpoints trained on it, and is never
    # collected for training. '' for the training tasks.
    base_task: str = ''
    # Keyframes a policy episode may take (evaluate's default --keyframe-budget): act's 8, or more
    # where the expert itself needs more (its keyframe count plus a margin for corrections).
    keyframe_budget: int = 8
    # Whether `build` takes a `distractor_pool` (palette colours its distractors are drawn from
    # first): a collect option for demonstrations with confusable distractors, never used by
    # evaluate, so the evaluation layouts stay the task's own distribution.
    takes_distractor_pool: bool = False

    def check_counterpart(self, variation: int, pool: Sequence[str]) -> None:
        """ValueError unless `build(..., pool, counterpart=True)` works for `variation`.

        A counterpart episode is the scene (variation, seed, pool) builds, with the instruction
        naming the layout's first pool distractor instead (collect --counterpart). Only tasks
        whose distractors are what other instructions name have one.
        """
        raise ValueError(f'task {self.name!r} has no counterpart episodes')

    @abstractmethod
    def variation_count(self) -> int:
        """Return the number of variations (instructions)."""

    @abstractmethod
    def instruction(self, variation: int) -> str:
        """Return the language instruction of `variation`."""

    @abstractmethod
    def build(self, world, variation: int, rng: np.random.Generator) -> TaskEpisode:
        """Add the episode's bodies to `world` (via world.add_object) and return the episode."""

    def check_variation(self, variation: int) -> int:
        """`variation` as an int, or ValueError saying the valid range."""
        if (
            isinstance(variation, bool)
            or not isinstance(variation, (int, np.integer))
            or not 0 <= int(variation) < self.variation_count()
        ):
            raise ValueError(
                f'task {self.name!r}: variation {variation!r} is not in '
                f'0..{self.variation_count() - 1}'
            )
        return int(variation)


class ChoiceTask(Task):
    """A task whose variations are one word each, filled into a template (drawer, tap, target)."""

    choices: tuple[str, ...] = ()
    template: str = '{}'

    def variation_count(self) -> int:
        return len(self.choices)

    def instruction(self, variation: int) -> str:
        return self.template.format(self.choices[self.check_variation(variation)])
