"""The PyBullet conveyor against its specification (the reference task) and physics."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from bullet_sim.conveyor_world import BulletConveyor
from bullet_sim.errors import UrdfError
from habitbench.errors import ConfigError
from tasks.conveyor import (
    IMAGE_TOPIC,
    JOINT_STATES_TOPIC,
    PUSH_ACTION_NS,
    TIMING_PRESETS,
    ConveyorConfig,
    ReferenceConveyor,
)
from tasks.registry import build_config, get_task, make_task
from urdf import URDF_DIR, scene

pytestmark = pytest.mark.bullet

PHASE_LOCKED = TIMING_PRESETS["phase-locked"]


@pytest.fixture(scope="module")
def world():
    # the phase-locked reading: these tests check exact cycles and instants against it
    w = BulletConveyor(ConveyorConfig(**PHASE_LOCKED))
    yield w
    w.close()


def _pa_with_block_at(world, x, belt_speed=8.0):
    """Reset and push once, with block 0's centre at ``x`` at the PushArm midpoint."""
    world.reset(0)
    latency = x / belt_speed - PUSH_ACTION_NS / 2 / 1e9
    return world.step(2, latency)


def agreement(world, actions, shift_at=None):
    ref = ReferenceConveyor(world.initial_config)
    world.reset(0)
    same = 0
    for i, a in enumerate(actions):
        if i == shift_at:
            world.set_parameter("belt_speed", 13.2)
            ref.set_parameter("belt_speed", 13.2)
        s, r = world.step(int(a)), ref.step(int(a))
        same += s.perceptions == r.perceptions and abs(s.reward - r.reward) < 1e-9
    return same / len(actions)


def test_pushed_cube_leaves_the_belt(world):
    result = _pa_with_block_at(world, 6.0)
    assert result.perceptions == (0, 1)
    assert result.reward == pytest.approx(0.97)
    assert world.stats()["blocks_pushed"] == 1
    # the cube was released by the contact and collected only once off the belt
    assert not world.cubes.free and 0 not in world.cubes.carried


def test_empty_push_earns_minus_003_and_senses_no_contact(world):
    result = _pa_with_block_at(world, 4.0)  # block 0 well upstream of C_a
    assert result.perceptions == (0, 0)
    assert result.reward == pytest.approx(-0.03)
    assert world.stats()["empty_pushes"] == 1 and not world.cubes.free


def test_event_log_tells_each_pushed_block_and_where_it_was():
    """The ledger's event log (what the convergence benchmark explains blocks with): a block
    at 6.0 at the PushArm's midpoint is met by the face there, pushed, and leaves over a side;
    kept only when asked for, and emptied by a reset."""
    w = BulletConveyor(ConveyorConfig(**PHASE_LOCKED))
    try:
        assert w.cubes.events is None
        w.cubes.events = []
        _pa_with_block_at(w, 6.0)
        mine = [(k, what, x) for k, j, what, x in w.cubes.events if j == 0]
        assert [what for _, what, _ in mine] == ["face", "pushed", "off a side"]
        assert all(k == 1 for k, _, _ in mine)
        assert mine[0][2] == pytest.approx(6.0, abs=1e-6)
        _pa_with_block_at(w, 4.0)  # reset: the log starts again; an empty push meets nothing
        assert w.cubes.events == []
    finally:
        w.close()


@pytest.mark.parametrize(
    "x, pushed", [(5.45, False), (5.53, True), (6.0, True), (6.42, True), (6.55, False)]
)
def test_contact_window_is_c_a(world, x, pushed):
    result = _pa_with_block_at(world, x)
    assert result.perceptions[1] == int(pushed)
    assert result.reward == pytest.approx(0.97 if pushed else -0.03)


def test_cube_moves_at_belt_speed_seen_by_the_camera(world):
    """Two looks 98 ms apart see the same cube displaced by BS x dt (within 1 %)."""
    world.reset(0)
    world.step(1, 1.6 / 8 - 0.049)  # block 0 near 1.6 at the look
    first = dict(world.last_detections)
    t_first = world.sim_time_ns
    world.step(1)
    second = dict(world.last_detections)
    (label,) = set(first) & set(second)  # the same cube, by its image-tracker identity
    dt = (world.sim_time_ns - t_first) / 1e9
    speed = (second[label] - first[label]) / dt
    assert speed == pytest.approx(8.0, rel=0.01)
    # and the kinematic cube body really is where the lattice puts it
    x = world.client.bullet.getBasePositionAndOrientation(world.cubes.carried[0])[0][0]
    sense = world.sim_time_ns - 98_484_848 // 2 - 98_484_848 % 2
    assert x == pytest.approx(world.belt_x(world.belt.block_position(0, sense)), abs=1e-6)


def test_riding_cubes_are_placed_after_a_render_at_the_same_instant():
    """A render places the riding cubes for its frame and puts them back where they were; a
    placement at the render's instant then still moves every one to its lattice place (the
    old cache claimed the instant placed and did nothing: cubes stood 1.43 m off)."""
    from bullet_sim.overview import OverviewCamera

    w = BulletConveyor(ConveyorConfig(action_jitter_ns=0, latency_jitter_ns=0))
    try:
        for _ in range(7):
            w.step(0)
        OverviewCamera(w, 32, 24).render()
        t = w.sim_time_ns
        w.cubes.pin_carried(t)
        assert w.cubes.carried
        space = w.config.space_length_m
        for j, body in w.cubes.carried.items():
            x = w.client.get_pose(body)[0][0]
            assert x == pytest.approx(scene.BELT_START_X + w.cubes.riding_position(j, t) * space)
    finally:
        w.close()


def test_released_cube_is_dragged_by_belt_friction_and_rides_again(world):
    from bullet_sim.cubes import FreeCube

    world.reset(0)
    world.step(0, 0.2)
    world.cubes.pin_carried(world.clock.t_ns)
    body = world.cubes.carried.pop(0)
    world.cubes.set_mass(body, scene.CUBE_MASS)
    world.cubes.free[body] = FreeCube(0)
    b = world.client.bullet
    b.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0))  # a cube at rest on the moving belt
    speeds = []
    for _ in range(120):
        world.clock.step(world.dt_ns)
        if body not in world.cubes.free:
            break
        speeds.append(b.getBaseVelocity(body)[0][0])
    assert speeds[0] < 0.1 and max(speeds) > 0.35  # friction accelerates it towards 0.4 m/s
    assert world.cubes.carried.get(0) == body  # it rides the belt again, behind its lattice place
    assert world.cubes.offsets[0][0] < 0


@pytest.mark.parametrize("rotation", range(5))
def test_cyclic_policy_agrees_with_reference(world, rotation):
    cycle = [0, 0, 0, 0, 2]
    cycle = cycle[rotation:] + cycle[:rotation]
    assert agreement(world, [cycle[i % 5] for i in range(400)]) == 1.0


def test_paper_optimal_policy_holds_in_physics(world):
    world.reset(0)
    total = sum(world.step(a).reward for a in [0, 0, 2, 0, 0] * 60)
    assert total == pytest.approx(59 * 0.97 - 0.03)  # every block after the first
    fast = BulletConveyor(ConveyorConfig(belt_speed=13.2, **PHASE_LOCKED))
    try:
        rewards = {}
        for rot in range(3):
            fast.reset(0)
            cyc = [[0, 0, 2], [0, 2, 0], [2, 0, 0]][rot]
            rewards[rot] = sum(fast.step(a).reward for a in cyc * 60)
        assert max(rewards.values()) >= 58 * 0.97 - 2 * 0.03
    finally:
        fast.close()


def test_random_policy_agreement(world):
    """Random actions put blocks at every phase, edges included (see docs/bullet.md)."""
    actions = np.random.default_rng(1).integers(0, 3, 600)
    assert agreement(world, actions) >= 0.99
    assert agreement(world, actions, shift_at=300) >= 0.99


@pytest.mark.parametrize("shift_at", [None, 300])
def test_fixed_sequences_agree_under_the_default_paper_timing(shift_at):
    """The default timing (0.1 s actions with jitter) puts blocks at every phase of C_a; the
    backends still agree on >= 99 % of decisions (the benchmark measures 99.52-100 % over
    2,500; docs/bullet.md, "Agreement")."""
    default = BulletConveyor(ConveyorConfig())
    try:
        cyclic = [[0, 0, 2][i % 3] for i in range(600)]
        random = np.random.default_rng(2).integers(0, 3, 600)
        assert agreement(default, cyclic, shift_at) >= 0.99
        assert agreement(default, random, shift_at) >= 0.99
    finally:
        default.close()


def test_same_seed_bitwise_identical_and_reset_restores(world):
    actions = np.random.default_rng(5).integers(0, 3, 150)

    def trace(w):
        w.reset(7)
        out = []
        for a in actions:
            s = w.step(int(a))
            out.append(
                (
                    s.perceptions,
                    s.reward,
                    tuple(s.info["joint_state"][1]),
                    tuple(s.info["joint_state"][2]),
                )
            )
        return out, w.stats()

    first = trace(world)
    assert trace(world) == first  # reset restored the t = 0 snapshot
    other = BulletConveyor(ConveyorConfig(**PHASE_LOCKED), seed=7)
    try:
        assert trace(other) == first  # a fresh world in the same process
    finally:
        other.close()


def test_step_info_for_the_bag(world):
    world.reset(0)
    result = world.step(1)
    names, pos, vel, eff = result.info["joint_state"]
    assert names[0] == "shoulder_pan_joint" and len(pos) == len(vel) == len(eff) == 6
    image = result.info["image"]
    assert image.dtype == np.uint8 and image.shape == (24, 128, 3)
    fx, fy, cx, cy = result.info["camera_intrinsics"]
    assert fx == pytest.approx(fy) and cx == pytest.approx(63.5)
    assert "belt_innovation" in result.info["signals"]
    assert world.step(0).info.get("image") is None


@pytest.mark.parametrize(
    "params, word",
    [
        ({"belt_speed": "0"}, "belt_speed"),
        ({"inter_block_distance": "-1"}, "inter_block_distance"),
        ({"camera_zone": "5.5,6.5", "arm_zone": "1.5,2.5"}, "upstream"),
    ],
)
def test_bad_belt_parameters_refused_on_the_bullet_path(params, word):
    with pytest.raises(ConfigError, match=word):
        plugin = get_task("conveyor")
        make_task(plugin, "bullet", build_config(plugin, "regular", params), 0)


def test_missing_urdf_names_the_file(tmp_path):
    with pytest.raises(UrdfError, match="conveyor_belt.urdf"):
        BulletConveyor(ConveyorConfig(), urdf_dir=str(tmp_path))


def test_malformed_urdf_names_the_file(tmp_path):
    for f in URDF_DIR.glob("*.urdf"):
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "cube.urdf").write_text("<robot name='cube'><link name='cube'>")
    with pytest.raises(UrdfError, match="cube.urdf"):
        BulletConveyor(ConveyorConfig(), urdf_dir=str(tmp_path))


def test_geometry_window_is_one_space():
    # the face meets a cube when their footprints overlap along the belt: one space, plus
    # the 0.4 mm that the paddle's face, turned by the pan, loses at its corners (measured with
    # the contact landing, the same at 240, 480 and 960 Hz)
    assert scene.CUBE_SIZE + scene.PUSHER_WIDTH == pytest.approx(scene.SPACE_M + 0.0004)


def test_cli_run_with_bullet_backend(tmp_path, capsys):
    from habitbench_cli import main

    out = tmp_path / "run"
    code = main(
        [
            "run",
            "--backend",
            "bullet",
            "--controller",
            "random",
            "--decisions",
            "60",
            "--seed",
            "3",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["decisions"] == 60 and "blocks_pushed" in summary
    from rosbags.rosbag1 import Reader

    with Reader(out / "run.bag") as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
    # joint states at the driver's 125 Hz, not one per decision
    assert counts[JOINT_STATES_TOPIC] == pytest.approx(summary["sim_time_s"] * 125, abs=2)
    assert counts[IMAGE_TOPIC] == summary["task_stats"]["looks"] > 0


def test_replayed_approach_pushes_like_a_fully_integrated_one():
    """Resuming a sweep from its pre-integrated approach changes no outcome."""
    full = BulletConveyor(ConveyorConfig(), replay_approach=False)
    replayed = BulletConveyor(ConveyorConfig())
    try:
        for x in (5.45, 5.51, 5.8, 6.2, 6.44, 6.52):
            a, b = _pa_with_block_at(full, x), _pa_with_block_at(replayed, x)
            assert (a.perceptions, a.reward) == (b.perceptions, b.reward)
        actions = np.random.default_rng(4).integers(0, 3, 300)
        full.reset(0)
        replayed.reset(0)
        same = sum(full.step(int(a)).reward == replayed.step(int(a)).reward for a in actions)
        assert same >= 297
    finally:
        full.close()
        replayed.close()


def test_painted_belt_gives_the_same_images():
    painted = BulletConveyor(ConveyorConfig())
    drawn = BulletConveyor(ConveyorConfig(), paint_belt=False)
    try:
        seen = 0
        for latency in (0.15, 0.2, 0.25, 0.3):
            a, b = painted.step(1, latency), drawn.step(1, latency)
            assert np.array_equal(a.info["image"], b.info["image"])
            seen += a.perceptions[0]
        assert seen > 0  # some frames show a cube
    finally:
        painted.close()
        drawn.close()


def test_rgb_detection_agrees_with_the_segmentation_mask():
    """Cubes are detected from the RGB image; the mask (ground truth) is only the oracle:
    on 300 images at random belt phases, speeds and spacings the two find the same cubes at
    the same places."""
    rng = np.random.default_rng(4)
    images = 0
    for ibd in (1.5, 2.0, 4.0):
        w = BulletConveyor(ConveyorConfig(inter_block_distance=ibd))
        try:
            for _ in range(100):
                w.reset(0)
                w.step(1, float(rng.uniform(0.0, 1.0)))
                rgb, seg = w.camera.capture()
                from_rgb = w.camera.detect_rgb(rgb)
                from_mask = sorted(d.x for d in w.camera.detect(seg, w.cubes.bodies))
                assert from_rgb == pytest.approx(from_mask, abs=1e-9)
                images += bool(from_mask)
        finally:
            w.close()
    assert images > 150  # most images show a cube


def test_cached_arm_reads_follow_every_step_and_reset():
    """The arm's joint states and paddle pose are read once per physics state: a read after a
    step, a shorter step or a joint reset sees the new state, never the cached one."""
    w = BulletConveyor(ConveyorConfig(**PHASE_LOCKED))
    try:
        arm, c = w.arm, w.client

        def fresh():
            states = c.joint_states(arm.body, arm.joints)
            return (
                [s[0] for s in states],
                [s[1] for s in states],
                c.link_state(arm.body, arm.pusher_link, 0, 1)[0],
            )

        w.step(2)  # a sweep: the arm moves
        arm.start_sweep(arm.omega, arm.rest_offset, w.clock.t_ns)
        seen = []
        for change in ("step", "step_for", "reset", "step"):
            before = arm.joint_state()[1]
            if change == "step":
                arm.track(w.clock.t_ns + w.dt_ns, w.clock.t_ns)
                c.step()
                w.clock.t_ns += w.dt_ns
            elif change == "step_for":
                arm.track(w.clock.t_ns + w.dt_ns // 3, w.clock.t_ns)
                c.step_for(w.dt_ns / 3 / 1e9)
                w.clock.t_ns += w.dt_ns // 3
            else:
                q = list(arm.centre_pose)
                q[0] += 0.01
                arm.set_joint_state(tuple(q), (0.0,) * 6)
            q, qd, paddle = fresh()
            assert arm.joint_state()[1] == q and arm.joint_state()[2] == qd
            assert arm.joint_tuple()[0] == tuple(q)
            assert arm.pusher_position() == paddle
            seen.append(q != before)
        assert all(seen)  # each change moved the arm: a stale read would have failed
    finally:
        w.close()


def test_landing_query_skips_only_cubes_that_cannot_be_within_reach():
    """The contact landing asks PyBullet for closest points only about cubes within the
    paddle's and cube's bounding radii (plus a step's reach) along the belt: for cubes in any
    orientation around the paddle, the true distance is never below the along-belt distance
    minus those radii, so a skipped cube could not have had a point within reach."""
    from bullet_sim.contacts import REACH_SPARE_M

    w = BulletConveyor(ConveyorConfig(**PHASE_LOCKED))
    try:
        b, arm, c = w.client.bullet, w.arm, w.client
        radii = w.clock.contacts.reach_margin - REACH_SPARE_M
        assert 0.04 < radii < 0.2  # a finite bound: the query is filtered
        cube = w.cubes.bodies[0]
        x_p, y_p, z_p = arm.pusher_position()
        rng = np.random.default_rng(16)
        closest_ratio = 0.0
        for _ in range(400):
            dx = float(rng.uniform(-0.12, 0.12))
            pos = (x_p + dx, y_p + float(rng.uniform(-0.03, 0.03)), z_p + rng.uniform(-0.04, 0.0))
            orn = b.getQuaternionFromEuler(rng.uniform(-np.pi, np.pi, 3).tolist())
            c.set_pose(cube, pos, orn)
            b.performCollisionDetection()
            points = b.getClosestPoints(arm.body, cube, 1.0, arm.pusher_link, -1)
            distance = min(p[8] for p in points)
            assert distance >= abs(dx) - radii - 1e-9
            if abs(dx) > 0.03:
                closest_ratio = max(closest_ratio, (abs(dx) - max(distance, 0.0)) / radii)
        assert closest_ratio > 0.3  # the bound is not vacuous: some cubes came close to it
    finally:
        w.close()


def test_both_backends_pay_by_the_one_reward_rule_of_the_task(monkeypatch):
    """The reward of every step, on either backend, is what the task's rule
    (:meth:`tasks.conveyor.ActionCounts.settle`) says, given what the world decided."""
    from tasks.conveyor import ActionCounts

    seen = []

    def settle(self, cfg, action, hits=0):
        seen.append((action, hits))
        return 10.0 * action + hits

    monkeypatch.setattr(ActionCounts, "settle", settle)
    cfg = ConveyorConfig(**PHASE_LOCKED)
    bullet = BulletConveyor(cfg)
    try:
        for task in (ReferenceConveyor(cfg), bullet):
            seen.clear()
            rewards = [task.step(a).reward for a in (0, 1, 2, 0, 0, 2)]
            assert rewards == [10.0 * a + hits for a, hits in seen] and len(seen) == 6
    finally:
        bullet.close()
