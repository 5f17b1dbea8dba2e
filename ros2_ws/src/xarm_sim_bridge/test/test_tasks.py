"""The task suite: templates, deterministic resets, success checks, the experts (no ROS)."""

import json
import re

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from xarm_sim_bridge.expert import InProcessExecutor, run_expert_episode
from xarm_sim_bridge.sim_world import SimConfig, SimWorld
from xarm_sim_bridge.tasks import (
    COLOUR_NAMES,
    TASKS,
    UnknownTask,
    get_task,
    parse_episode_request,
    start_episode,
)
from xarm_sim_bridge.tasks.push_buttons import PRESS_DEPTH, SEQUENCES, TRAVEL

COLOUR = '(' + '|'.join(COLOUR_NAMES) + ')'
TEMPLATES = {
    'open_drawer': r'open the (top|middle|bottom) drawer',
    'turn_tap': r'turn (left|right) tap',
    'slide_block': rf'slide the block to {COLOUR} target',
    'push_buttons': rf'push the {COLOUR} button(, then the {COLOUR} button){{0,2}}',
    'stack_blocks': rf'stack [234] {COLOUR} blocks',
    'close_jar': rf'close the {COLOUR} jar',
    'meat_off_grill': r'take the (chicken|steak) off the grill',
    'put_in_drawer': r'put the item in the (top|middle|bottom) drawer',
    'drag_stick': rf'use the stick to drag the cube onto the {COLOUR} target',
    'sweep_to_dustpan': r'sweep dirt to the (short|tall) dustpan',
    'kitchen_oven': r'open the oven door',
    'kitchen_faucet': r'turn the faucet back to the centre',
    'kitchen_teapot': r'put the teapot on the stove',
}
# The kitchen tasks: one instruction, variations = kitchen x distractors.
KITCHEN_TASKS = ('kitchen_oven', 'kitchen_faucet', 'kitchen_teapot')
COUNTS = {
    'open_drawer': 3,
    'turn_tap': 2,
    'slide_block': 4,
    'push_buttons': 50,
    'stack_blocks': 60,
    'close_jar': 20,
    'meat_off_grill': 2,
    'put_in_drawer': 3,
    'drag_stick': 20,
    'sweep_to_dustpan': 2,
    'kitchen_oven': 4,
    'kitchen_faucet': 4,
    'kitchen_teapot': 4,
}
# The generalisation tasks (GNFactor Table 6) and the task each varies.
GENERALISATION = {
    'slide_l': 'slide_block',
    'slide_s': 'slide_block',
    'open_n': 'open_drawer',
    'turn_n': 'turn_tap',
    'push_d': 'push_buttons',
    'drag_d': 'drag_stick',
}
for _name, _base in GENERALISATION.items():
    TEMPLATES[_name], COUNTS[_name] = TEMPLATES[_base], COUNTS[_base]
# One (variation, seed) per task for the expert run: the slowest kinds are avoided.
EXPERT_CASES = {
    'open_drawer': (2, 11),
    'turn_tap': (1, 11),
    'slide_block': (3, 11),
    'push_buttons': (7, 11),
    'stack_blocks': (3, 11),
    'close_jar': (4, 11),
    'meat_off_grill': (1, 11),
    'slide_l': (3, 11),
    'slide_s': (3, 11),
    'open_n': (2, 11),
    'turn_n': (1, 11),
    'push_d': (7, 11),
    'put_in_drawer': (1, 11),
    'drag_stick': (5, 11),
    'sweep_to_dustpan': (1, 11),
    'drag_d': (5, 11),
    'kitchen_oven': (3, 11),
    'kitchen_faucet': (1, 11),
    'kitchen_teapot': (2, 11),
}


@pytest.fixture(scope='module')
def world():
    w = SimWorld(SimConfig())
    yield w
    w.close()


@pytest.fixture(scope='module')
def executor(world):
    return InProcessExecutor(world)


def snapshot(world) -> np.ndarray:
    """Every task body's base pose and joint positions, flattened."""
    values = []
    for body in world.objects:
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)
        values += [*pos, *orn]
        for j in range(pb.getNumJoints(body, physicsClientId=world.client)):
            values.append(pb.getJointState(body, j, physicsClientId=world.client)[0])
    return np.array(values)


@pytest.mark.parametrize('name', list(TASKS))
def test_variations_and_instruction_templates(name):
    task = get_task(name)
    assert task.variation_count() == COUNTS[name]
    texts = [task.instruction(v) for v in range(task.variation_count())]
    for text in texts:
        assert re.fullmatch(TEMPLATES[name], text), text
    if name in KITCHEN_TASKS:  # one instruction for every kitchen and distractor setting
        assert len(set(texts)) == 1
    else:
        assert len(set(texts)) == len(texts), 'two variations share an instruction'
    for bad in (-1, task.variation_count(), 1.5, True):
        with pytest.raises(ValueError, match='variation'):
            task.instruction(bad)


@pytest.mark.parametrize('name', list(GENERALISATION))
def test_generalisation_tasks_keep_their_base_tasks_instructions(name):
    task, base = get_task(name), get_task(GENERALISATION[name])
    assert task.base_task == base.name and base.base_task == ''
    assert [task.instruction(v) for v in range(task.variation_count())] == [
        base.instruction(v) for v in range(base.variation_count())
    ]


def test_generalisation_scenes_differ_from_their_base_as_named(world):
    def first_body_size(name):
        start_episode(world, name, 0, 3)
        return [pb.getVisualShapeData(b, physicsClientId=world.client)[0][3] for b in world.objects]

    def body_count(name):
        start_episode(world, name, 0, 3)
        return len(world.objects)

    from xarm_sim_bridge.tasks.slide_block import BLOCK_HALF

    block = [s for s in first_body_size('slide_block') if s[2] > 0.01]  # the block, not targets
    assert np.allclose(block[0], [2 * BLOCK_HALF] * 3)
    assert np.allclose([s for s in first_body_size('slide_l') if s[2] > 0.01][0], [0.06] * 3)
    assert np.allclose([s for s in first_body_size('slide_s') if s[2] > 0.01][0], [0.03] * 3)
    assert body_count('push_d') == body_count('push_buttons') + 2  # the two jars
    assert body_count('drag_d') == body_count('drag_stick') + 2  # the two buttons
    for name, base, limit in (('open_n', 'open_drawer', 0.08), ('turn_n', 'turn_tap', 0.10)):
        ys = []
        for seed in range(8):
            start_episode(world, name, 0, seed)
            pos = pb.getBasePositionAndOrientation(world.objects[0], physicsClientId=world.client)[
                0
            ]
            ys.append(abs(pos[1]))
        assert min(ys) > limit + 0.05, (name, ys)  # never where the base task puts it


def test_push_button_sequences_and_stack_variations():
    assert len(SEQUENCES) == 50
    assert {len(s) for s in SEQUENCES} == {1, 2, 3}
    assert all(len(set(s)) == len(s) for s in SEQUENCES)
    stack = get_task('stack_blocks')
    assert stack.instruction(0) == 'stack 2 red blocks'
    assert stack.instruction(59) == 'stack 4 white blocks'
    assert get_task('push_buttons').instruction(0) == 'push the ' + ', then the '.join(
        f'{c} button' for c in SEQUENCES[0]
    )


@pytest.mark.parametrize('name', list(TASKS))
def test_reset_is_deterministic_from_the_seed(world, name):
    variation = TASKS[name].variation_count() - 1
    first = snapshot_after(world, name, variation, 5)
    other = snapshot_after(world, name, variation, 6)
    again = snapshot_after(world, name, variation, 5)
    np.testing.assert_array_equal(first, again)
    assert first.shape != other.shape or np.max(np.abs(first - other)) > 0.01, (
        'a different seed gave the same layout'
    )
    fresh = SimWorld(SimConfig())
    try:
        np.testing.assert_allclose(snapshot_after(fresh, name, variation, 5), first, atol=1e-9)
    finally:
        fresh.close()


def snapshot_after(world, name, variation, seed) -> np.ndarray:
    start_episode(world, name, variation, seed)
    return snapshot(world)


@pytest.mark.parametrize('name', list(TASKS))
def test_success_after_the_expert_and_not_after_no_action(world, executor, name):
    variation, seed = EXPERT_CASES[name]
    episode = start_episode(world, name, variation, seed)
    executor.reset()
    executor.run_for(1.0)
    assert not episode.success(world), 'solved without doing anything'
    json.dumps(episode.state(world))  # /sim/task_state: plain JSON (numpy scalars are not)
    result = run_expert_episode(world, executor, name, variation, seed)
    assert [o.status for o in result.outcomes] == ['SUCCEEDED'] * len(result.outcomes), (
        result.outcomes
    )
    assert result.success
    # A policy gets enough keyframes to do what the expert does (evaluate's default budget).
    assert len(result.outcomes) <= get_task(name).keyframe_budget


def test_push_buttons_wrong_order_is_a_failure(world):
    variation = next(v for v, s in enumerate(SEQUENCES) if len(s) == 2)
    episode = start_episode(world, 'push_buttons', variation, 1)
    for body in reversed(episode.targets):  # press the instructed buttons the wrong way round
        pb.resetJointState(body, 0, -0.01, physicsClientId=world.client)
        episode.update(world)
        pb.resetJointState(body, 0, 0.0, physicsClientId=world.client)
    assert not episode.success(world)


def test_push_buttons_expert_bottoms_each_cap_out(world, executor):
    # The demonstrated press is what the policy learns to reach, within a fraction of a voxel
    # cell: it must go well past PRESS_DEPTH, so the expert presses the whole stroke.
    variation = next(v for v, s in enumerate(SEQUENCES) if len(s) == 3)
    episode = start_episode(world, 'push_buttons', variation, 2)
    deepest = dict.fromkeys(episode.buttons, 0.0)

    def track(w) -> None:
        episode.update(w)
        for body in deepest:
            q = pb.getJointState(body, 0, physicsClientId=w.client)[0]
            deepest[body] = min(deepest[body], q)

    executor.reset(on_tick=track)
    outcomes = [executor.execute(kf) for kf in episode.expert_keyframes(world)]
    assert [o.status for o in outcomes] == ['SUCCEEDED'] * len(outcomes), outcomes
    assert episode.success(world)
    for body in episode.targets:  # m, joint down is negative
        assert deepest[body] < -(TRAVEL - 0.0015) < -(PRESS_DEPTH + 0.005), deepest
    for body in set(episode.buttons) - set(episode.targets):
        assert deepest[body] > -0.001, deepest  # the distractor was never touched


@pytest.mark.parametrize('name, joint_of_other', [('open_drawer', 0), ('turn_tap', 1)])
def test_moving_the_wrong_articulation_is_a_failure(world, name, joint_of_other):
    # Variation 2 = top drawer, 0 = left tap; move the bottom drawer / right tap instead.
    episode = start_episode(world, name, 2 if name == 'open_drawer' else 0, 3)
    pb.resetJointState(
        episode.body,
        joint_of_other,
        1.5 if name == 'turn_tap' else 0.15,
        physicsClientId=world.client,
    )
    assert not episode.success(world)
    pb.resetJointState(
        episode.body,
        2 if name == 'open_drawer' else 0,
        1.5 if name == 'turn_tap' else 0.15,
        physicsClientId=world.client,
    )
    assert episode.success(world)


def test_slide_block_on_another_target_is_a_failure(world):
    episode = start_episode(world, 'slide_block', 0, 2)
    wrong = next(c for c in episode.targets if c != episode.colour)
    for colour, expected in ((wrong, False), (episode.colour, True)):
        x, y = episode.targets[colour]
        pb.resetBasePositionAndOrientation(
            episode.block, [x, y, 0.0225], [0, 0, 0, 1], physicsClientId=world.client
        )
        assert episode.success(world) is expected


def test_stack_needs_the_right_colour_and_count(world):
    episode = start_episode(world, 'stack_blocks', 4, 2)  # 4 = "stack 3 maroon blocks"
    assert episode.count == 3
    column = episode.distractors[:1] + episode.targets[:2]
    for level, body in enumerate(column):  # a distractor at the bottom: only 2 + 1 wrong
        pb.resetBasePositionAndOrientation(
            body,
            [*episode.zone, 0.0225 + 0.045 * level],
            [0, 0, 0, 1],
            physicsClientId=world.client,
        )
    assert episode.stacked(world) == 0 and not episode.success(world)
    for level, body in enumerate(episode.targets[:3]):
        pb.resetBasePositionAndOrientation(
            body,
            [*episode.zone, 0.0225 + 0.045 * level],
            [0, 0, 0, 1],
            physicsClientId=world.client,
        )
    pb.resetBasePositionAndOrientation(
        episode.distractors[0], [0.3, 0.3, 0.0225], [0, 0, 0, 1], physicsClientId=world.client
    )
    assert episode.stacked(world) == 3 and episode.success(world)


TRAINED = ('lime', 'gray', 'azure', 'orange')  # the main job's four single-button variations


def test_push_buttons_distractor_pool_puts_a_confusable_colour_in_every_layout(world):
    single = {s[0]: v for v, s in enumerate(SEQUENCES) if len(s) == 1 and s[0] in TRAINED}
    assert set(single) == set(TRAINED)
    own, pooled = [], []
    for seed in range(40):
        colour = TRAINED[seed % 4]
        for pool, into in (((), own), (TRAINED, pooled)):
            episode = start_episode(world, 'push_buttons', single[colour], seed, pool)
            distractors = [c for b, c in episode.buttons.items() if b not in episode.targets]
            assert len(distractors) == 2 and colour not in distractors
            assert len(set(episode.buttons.values())) == 3
            into.append(sum(c in TRAINED for c in distractors))
    assert min(pooled) >= 1  # every pooled layout shows another trained colour
    assert min(own) == 0  # the task's own layouts often show none (evaluation's distribution)
    # ... and still untrained colours: the second distractor comes from the whole palette.
    assert sum(n == 1 for n in pooled) > 20, pooled


def test_an_empty_distractor_pool_keeps_the_tasks_own_layouts(world):
    for seed in (3, 100000, 200004):
        first = snapshot_after(world, 'push_buttons', 1, seed)
        start_episode(world, 'push_buttons', 1, seed, ())
        np.testing.assert_array_equal(snapshot(world), first)
    colours = lambda pool: sorted(  # noqa: E731
        start_episode(world, 'push_buttons', 1, 11, pool).buttons.values()
    )
    assert colours(()) == colours(())
    assert colours(TRAINED) == colours(TRAINED)  # the pooled layout is seeded too


def scene(world, episode) -> list:
    """Each button's colour and base pose (mm, 1e-3 quaternion), sorted: what a camera sees."""
    out = []
    for body, colour in episode.buttons.items():
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=world.client)
        out.append((colour, *np.round(np.array(pos) * 1000), *np.round(np.array(orn), 3)))
    return sorted(out)


def test_a_counterpart_is_the_same_scene_with_the_other_answer(world, executor):
    single = {s[0]: v for v, s in enumerate(SEQUENCES) if len(s) == 1}
    for seed in range(12):
        colour = TRAINED[seed % 4]
        own = start_episode(world, 'push_buttons', single[colour], seed, TRAINED)
        own_scene, own_target = scene(world, own), own.targets[0]
        own_pose = pb.getBasePositionAndOrientation(own_target, physicsClientId=world.client)
        other = start_episode(world, 'push_buttons', single[colour], seed, TRAINED, True)
        assert scene(world, other) == own_scene
        named = other.buttons[other.targets[0]]
        assert named in TRAINED and named != colour and colour in other.buttons.values()
        assert other.variation == single[named]
        assert other.instruction == f'push the {named} button'
        pose = pb.getBasePositionAndOrientation(other.targets[0], physicsClientId=world.client)
        assert np.linalg.norm(np.subtract(pose[0], own_pose[0])) > 0.1  # the other button
    # The expert presses the named button, and only it.
    executor.reset(on_tick=other.update)
    outcomes = [executor.execute(kf) for kf in other.expert_keyframes(world)]
    assert [o.status for o in outcomes] == ['SUCCEEDED'] * len(outcomes), outcomes
    assert other.success(world) and other.state(world) == {'pressed': [named]}


def test_counterparts_are_refused_where_there_is_none(world):
    single = {s[0]: v for v, s in enumerate(SEQUENCES) if len(s) == 1}
    sequence = next(v for v, s in enumerate(SEQUENCES) if len(s) == 2)
    untrained = next(c for c in COLOUR_NAMES if c not in single)
    task = get_task('push_buttons')
    for variation, pool, message in [
        (single['lime'], (), 'need a distractor pool'),
        (sequence, TRAINED, 'single-button variation; variation'),
        (single['lime'], ('lime',), 'no colour besides'),
        (single['lime'], ('gray', untrained), f"no single-button variation names \\['{untrained}"),
    ]:
        with pytest.raises(ValueError, match=message):
            task.check_counterpart(variation, pool)
        with pytest.raises(ValueError, match=message):  # before the world is touched
            start_episode(world, 'push_buttons', variation, 0, pool, True)
    with pytest.raises(ValueError, match="'turn_tap' has no counterpart"):
        get_task('turn_tap').check_counterpart(0, TRAINED)
    task.check_counterpart(single['lime'], TRAINED)  # the main job's pool has them


def test_episode_requests_are_validated():
    ok = parse_episode_request(json.dumps({'task': 'turn_tap', 'variation': 1, 'seed': 4}), 'e1')
    assert (ok.task, ok.variation, ok.seed, ok.episode_id) == ('turn_tap', 1, 4, 'e1')
    assert ok.distractor_pool == ()
    pooled = parse_episode_request(
        json.dumps({'task': 'push_buttons', 'variation': 1, 'seed': 4, 'distractor_pool': TRAINED}),
        'e2',
    )
    assert pooled.distractor_pool == TRAINED and not pooled.counterpart
    doc = {'task': 'push_buttons', 'variation': 1, 'seed': 4, 'distractor_pool': TRAINED}
    assert parse_episode_request(json.dumps({**doc, 'counterpart': True}), 'e3').counterpart
    for text, message in [
        ('{"task": "fly", "variation": 0, "seed": 0}', 'unknown task'),
        ('{"task": "turn_tap", "variation": 2, "seed": 0}', 'variation 2'),
        ('{"task": "turn_tap", "variation": 0}', 'missing'),
        ('{"task": "turn_tap", "variation": 0, "seed": -1}', 'seed'),
        ('[1, 2]', 'JSON object'),
        ('task=turn_tap', 'not JSON'),
        ('{"task": "turn_tap", "variation": 0, "seed": 0, "distractor_pool": ["red"]}', 'has no'),
        (
            '{"task": "push_buttons", "variation": 0, "seed": 0, "distractor_pool": ["mauve"]}',
            'not in the palette',
        ),
        (
            '{"task": "push_buttons", "variation": 0, "seed": 0, "distractor_pool": "gray"}',
            'list of colour names',
        ),
        (
            '{"task": "push_buttons", "variation": 1, "seed": 0, "distractor_pool": ["gray"], '
            '"counterpart": 1}',
            'must be true or false',
        ),
        ('{"task": "push_buttons", "variation": 1, "seed": 0, "counterpart": true}', 'need a'),
    ]:
        with pytest.raises((UnknownTask, ValueError), match=message):
            parse_episode_request(text, 'x')


@pytest.mark.parametrize('name', list(TASKS))
def test_every_object_is_seen_by_the_128px_camera(world, name):
    from xarm_sim_bridge.camera_model import PinholeCamera, look_at

    camera = PinholeCamera.centred(128, 128, 110.0, look_at([1.1, 0.0, 0.55], [0.45, 0.0, 0.05]))
    start_episode(world, name, 0, 9)
    *_, seg = pb.getCameraImage(
        128,
        128,
        viewMatrix=camera.view_matrix(),
        projectionMatrix=camera.projection_matrix(),
        renderer=pb.ER_TINY_RENDERER,
        physicsClientId=world.client,
    )
    seg = np.asarray(seg).reshape(128, 128) & ((1 << 24) - 1)  # body id in the low 24 bits
    for body in world.objects:
        assert np.count_nonzero(seg == body) >= 4, f'{name}: body {body} hardly visible'


def _swapped(name: str, episode):
    """Return a copy of `episode` whose expert does the wrong thing: the distractor as target."""
    import copy

    wrong = copy.copy(episode)
    if name == 'close_jar':
        wrong.jars = episode.jars[::-1]
    elif name == 'meat_off_grill':
        wrong.pieces = episode.pieces[::-1]
    elif name == 'put_in_drawer':
        wrong.drawer = (episode.drawer + 1) % 3
    elif name == 'sweep_to_dustpan':
        wrong.pan, wrong.pan_yaw = episode.other_pan
    return wrong


@pytest.mark.parametrize(
    'name', ['close_jar', 'meat_off_grill', 'put_in_drawer', 'sweep_to_dustpan']
)
def test_doing_it_to_the_distractor_is_a_failure(world, executor, name):
    variation, seed = EXPERT_CASES[name]
    episode = start_episode(world, name, variation, seed)
    wrong = _swapped(name, episode)
    executor.reset(on_tick=episode.update)
    outcomes = [executor.execute(kf).status for kf in wrong.expert_keyframes(world)]
    executor.run_for(0.3)
    assert outcomes == ['SUCCEEDED'] * len(outcomes), outcomes
    assert wrong.success(world), 'the swapped expert did not do its (wrong) job'
    assert not episode.success(world), f'{name}: the distractor counted as the instructed one'


def test_the_keyframe_budget_covers_the_longest_expert_plans(world):
    for name, variation in (('stack_blocks', 2), ('put_in_drawer', 0)):  # 4 blocks; 13 steps
        episode = start_episode(world, name, variation, 0)
        n = len(episode.expert_keyframes(world))
        assert n <= get_task(name).keyframe_budget < n + 8, (name, n)


def test_kitchen_variations_are_kitchen_times_distractors(world):
    from xarm_sim_bridge.tasks.kitchen import KITCHENS

    scenes = [start_episode(world, 'kitchen_oven', v, 3).scene for v in range(4)]
    assert [sc.kitchen.name for sc in scenes] == ['compact', 'compact', 'wide', 'wide']
    assert [len(sc.distractors) for sc in scenes] == [0, 3, 0, 3]
    assert [len(sc.burners) for sc in scenes] == [2, 2, 4, 4]
    compact, wide = KITCHENS
    size = [(k.counter[1] - k.counter[0]) * (k.counter[3] - k.counter[2]) for k in KITCHENS]
    assert size[1] > 1.2 * size[0]
    # Mirrored layouts: the oven and the stove swap sides.
    assert np.sign(compact.oven[1]) == -np.sign(wide.oven[1]) == np.sign(wide.stove[1])


def test_kitchen_oven_needs_the_door_open_far_enough(world):
    episode = start_episode(world, 'kitchen_oven', 0, 5)
    assert episode.door_angle(world) == pytest.approx(0.0, abs=0.02)
    pb.resetJointState(episode.scene.oven, 0, 0.6, physicsClientId=world.client)
    assert not episode.success(world)
    pb.resetJointState(episode.scene.oven, 0, 1.0, physicsClientId=world.client)
    assert episode.success(world)


def test_kitchen_faucet_starts_turned_and_needs_the_centre(world):
    starts = [start_episode(world, 'kitchen_faucet', 0, s).faucet_angle(world) for s in range(8)]
    assert all(0.45 < abs(a) < 0.95 for a in starts), starts
    assert min(starts) < 0 < max(starts), 'the faucet starts turned to either side'
    episode = start_episode(world, 'kitchen_faucet', 2, 0)
    assert not episode.success(world)
    pb.resetJointState(episode.scene.faucet, 0, 0.3, physicsClientId=world.client)
    assert not episode.success(world)
    pb.resetJointState(episode.scene.faucet, 0, -0.05, physicsClientId=world.client)
    assert episode.success(world)


def test_kitchen_teapot_must_stand_upright_on_a_burner(world):
    from xarm_sim_bridge.tasks.kitchen import STOVE_TOP, place_teapot

    episode = start_episode(world, 'kitchen_teapot', 0, 2)
    scene = episode.scene
    assert not episode.success(world)  # it starts on the counter
    place_teapot(world, scene.teapot, scene.burners[0], 0.3, STOVE_TOP)
    world.step(60)
    assert episode.success(world)
    place_teapot(world, scene.teapot, scene.burners[0] + [0.07, 0.0], 0.3, STOVE_TOP)
    world.step(60)
    assert not episode.success(world), 'on the hob but off the burner'
    c = world.client
    pos, _ = pb.getBasePositionAndOrientation(scene.teapot, physicsClientId=c)
    lying = Rotation.from_euler('x', 90, degrees=True).as_quat().tolist()
    pb.resetBasePositionAndOrientation(
        scene.teapot, [*scene.burners[0], STOVE_TOP + 0.06], lying, physicsClientId=c
    )
    world.step(60)
    assert not episode.success(world), 'a teapot on its side is not on the stove'
