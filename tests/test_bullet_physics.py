"""The PyBullet world's physics as a roboticist would check it: no ghost bodies, joints within
their limits and sampled at a driver's rate, one rule for pushed cubes, results that do not
hinge on the time step. Each test failed on the world before these fixes (``Fidelity.legacy()``
reproduces it)."""

from __future__ import annotations

import numpy as np
import pytest

from bullet_sim.conveyor_world import BulletConveyor
from bullet_sim.joints import JOINT_STATE_HZ
from tasks.conveyor import JOINT_STATES_TOPIC, TIMING_PRESETS, ConveyorConfig, ReferenceConveyor
from urdf import scene
from urdf.ur5 import EFFORT_LIMITS, JOINT_NAMES, VELOCITY_LIMIT

pytestmark = pytest.mark.bullet

N = 600


@pytest.fixture(scope="module")
def audited():
    """A random policy through the speed shift, every physics step inspected."""
    world = BulletConveyor(ConveyorConfig())
    c, b = world.client, world.client.bullet
    seen = {"ghost_contacts": 0, "stale_cubes": 0, "max_qd": 0.0}
    step, step_for = c.step, c.step_for

    def inspect():
        simulated = set(world.cubes.dynamic) | set(world.cubes.free) | set(world.cubes.falling)
        for p in b.getContactPoints(bodyA=world.arm.body):
            seen["ghost_contacts"] += p[2] not in simulated
        # every riding cube is where the lattice says whenever the paddle can meet it; while
        # the paddle brakes away from the belt it is out of the cubes' collision group
        for j, body in world.cubes.carried.items() if world.clock.contacts.paddle_on else ():
            x = b.getBasePositionAndOrientation(body)[0][0]
            lattice = (
                scene.BELT_START_X
                + world.cubes.riding_position(j, world.clock.t_ns) * world.config.space_length_m
            )
            # pinned at the step's start: at most one step of belt travel (2.8 mm at 13.2)
            seen["stale_cubes"] += abs(x - lattice) > 0.004
        qd = [s[1] for s in c.joint_states(world.arm.body, world.arm.joints)]
        seen["max_qd"] = max(seen["max_qd"], *map(abs, qd))

    def s1():
        step()
        inspect()

    def s2(seconds):
        step_for(seconds)
        inspect()

    c.step, c.step_for = s1, s2
    results = []
    for i, a in enumerate(np.random.default_rng(1).integers(0, 3, N)):
        if i == N // 2:
            world.set_parameter("belt_speed", 13.2)
        results.append((int(a), world.step(int(a))))
    seen["stats"] = world.stats()
    c.step, c.step_for = step, step_for
    yield seen, results
    world.close()


def test_no_ghost_cubes(audited):
    seen, _ = audited
    assert seen["ghost_contacts"] == 0  # the paddle touched only cubes the ledger simulates
    assert seen["stale_cubes"] == 0  # every riding cube is where the lattice puts it


def test_joint_velocities_stay_within_the_limit(audited):
    seen, _ = audited
    assert seen["max_qd"] <= VELOCITY_LIMIT * 1.001


def test_joint_states_at_the_driver_rate_and_continuous(audited):
    _, results = audited
    samples = [s for _, r in results for s in r.info["joint_states"]]
    stamps = np.array([s[0] for s in samples])
    period = round(1e9 / JOINT_STATE_HZ)
    assert (np.diff(stamps) == period).all() and stamps[0] == 0
    assert stamps[-1] < results[-1][1].end_ns <= stamps[-1] + period
    for _, r in results:  # each step carries the samples of its own interval
        assert all(r.start_ns <= s[0] < r.end_ns for s in r.info["joint_states"])
    assert all(s[1] == JOINT_NAMES for s in samples)
    qd = np.array([s[3] for s in samples])
    q = np.array([s[2] for s in samples])
    # no teleport: between two samples no joint moves farther than its speed allows (+5 mrad
    # of wrist ringing, see test_recorded_joint_states_are_continuous_at_the_driver_rate)
    bound = np.maximum(np.abs(qd[1:]), np.abs(qd[:-1])) * (period / 1e9 + 1 / 240) + 5e-3
    assert (np.abs(np.diff(q, axis=0)) <= bound).all()
    moving = np.abs(qd[:, 0]) > 0.5
    assert moving.sum() > 0.05 * len(samples)  # the sweeps are sampled, not skipped


def test_one_rule_pushed_blocks_are_the_paid_ones(audited):
    seen, results = audited
    paid = sum(round(r.reward + 0.03) for a, r in results if a == 2)
    assert seen["stats"]["blocks_pushed"] == paid


def test_optimal_cycle_at_960_hz_agrees_with_the_reference():
    world = BulletConveyor(ConveyorConfig(), physics_hz=960)
    ref = ReferenceConveyor(ConveyorConfig())
    try:
        rewards = [(world.step(a).reward, ref.step(a).reward) for a in [0, 0, 2] * 200]
    finally:
        world.close()
    assert sum(w for w, _ in rewards) == pytest.approx(sum(r for _, r in rewards))


@pytest.mark.parametrize("belt_speed", [8.0, 13.2])
def test_rewards_converge_as_the_physics_step_shrinks(belt_speed):
    """The same action sequences earn the same rewards (within 1 %) at 240, 480 and 960 Hz:
    the contact is found where the boxes first touch, not where a step happens to end."""
    n = 1500
    sequences = {
        "DN-DN-PA": [0, 0, 2] * (n // 3),
        "DNx4-PA": [0, 0, 0, 0, 2] * (n // 5),
        "random": [int(a) for a in np.random.default_rng(1).integers(0, 3, n)],
    }
    # the phase-locked timing (no jitter): fixed instants, so only the step size differs;
    # under the paper's jitter one sequence of six (DNx4-PA) differs by one block in 66
    cfg = ConveyorConfig(belt_speed=belt_speed, **TIMING_PRESETS["phase-locked"])
    for name, actions in sequences.items():
        totals = []
        for hz in (240, 480, 960):
            world = BulletConveyor(cfg, physics_hz=hz)
            try:
                totals.append(sum(world.step(a).reward for a in actions))
            finally:
                world.close()
        scale = max(abs(t) for t in totals)
        assert max(totals) - min(totals) <= 0.01 * scale + 1e-9, (name, totals)


@pytest.mark.parametrize("durations", [None, "100000000,100000000,100000000"])
def test_recorded_joint_states_are_continuous_at_the_driver_rate(tmp_path, durations):
    """``habitbench run --backend bullet`` records /joint_states at 125 Hz, each message at
    its own stamp, and no joint moves between two messages farther than its speed allows:
    the sweeps are in the bag, and nothing snaps (under today's timing and the paper's)."""
    from rosbags.rosbag1 import Reader

    from habitbench_cli import main
    from recording import deserialize

    out = tmp_path / "run"
    args = [
        "run",
        "--backend",
        "bullet",
        "--controller",
        "random",
        "--decisions",
        "300",
        "--seed",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    if durations:
        args += ["--set", f"task.action_durations_ns={durations}"]
    assert main(args) == 0
    stamps, q, qd, effort = [], [], [], []
    with Reader(out / "run.bag") as bag:
        conns = [c for c in bag.connections if c.topic == JOINT_STATES_TOPIC]
        for c, _, raw in bag.messages(connections=conns):
            m = deserialize(raw, c.msgtype)
            assert list(m.name) == list(JOINT_NAMES)
            stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
            q.append(m.position)
            qd.append(m.velocity)
            effort.append(m.effort)
    stamps, q, qd = np.array(stamps), np.array(q), np.array(qd)
    period = round(1e9 / JOINT_STATE_HZ)
    assert (np.diff(stamps) == period).all()  # every 8 ms, in order, none missing
    assert (np.abs(qd) <= VELOCITY_LIMIT * 1.001).all()
    dt = period / 1e9 + 1 / 240  # a sample interval, plus the physics step it may straddle
    # + 5 mrad: the wrists ring for a few steps when a pushed cube leaves the paddle (faster
    # than 125 Hz samples their speed); the old snap to the rest pose was 50 mrad of the pan
    bound = np.maximum(np.abs(qd[1:]), np.abs(qd[:-1])) * dt + 5e-3
    assert (np.abs(np.diff(q, axis=0)) <= bound).all()
    assert (np.abs(qd[:, 0]) > 1.0).sum() > 20  # the sweeps are there
    assert (np.abs(np.array(effort)) <= np.array(EFFORT_LIMITS) * 1.001).all()


def test_replayed_braking_follows_the_integrated_one():
    """A sweep that met nothing brakes along its one-time integration: the same rewards, and
    the joint samples of 99 % of the 8 ms instants within 0.2 mrad (0.1 mm at the paddle) of
    integrating every approach and braking (the rest: wrist ringing after pushes, < 10 mrad)."""
    actions = [0, 0, 2] * 100 + [int(a) for a in np.random.default_rng(3).integers(0, 3, 300)]
    runs = []
    for replay in (True, False):
        world = BulletConveyor(ConveyorConfig(), replay_approach=replay)
        try:
            steps = [world.step(a) for a in actions]
        finally:
            world.close()
        runs.append(
            (
                [s.reward for s in steps],
                np.array([x[2] for s in steps for x in s.info["joint_states"]]),
            )
        )
    (r_replay, q_replay), (r_full, q_full) = runs
    assert sum(a == b for a, b in zip(r_replay, r_full, strict=True)) >= len(actions) - 3
    assert q_replay.shape == q_full.shape
    deviation = np.abs(q_replay - q_full).max(axis=1)
    assert np.percentile(deviation, 99) < 2e-4 and deviation.max() < 1e-2


def test_pushed_cube_falls_onto_the_table_before_it_is_collected():
    """A pushed cube is not parked in mid air: it falls off the belt onto the table under the
    scene (whose top is the world's z = 0) and is collected once it lies there."""
    world = BulletConveyor(ConveyorConfig())
    try:
        b = world.client.bullet
        world.step(2, 6.0 / 8 - 0.053)  # block 0 at C_a's centre at the midpoint: pushed
        assert world.stats()["blocks_pushed"] == 1
        (body,) = world.cubes.falling  # off the belt, counted, still falling
        heights = []
        step = world.client.step

        def watched():
            step()
            if body in world.cubes.falling:
                heights.append(b.getBasePositionAndOrientation(body)[0][2])

        world.client.step = watched
        while body in world.cubes.falling:
            world.step(0)
        world.client.step = step
        lowest = min(heights)
        # it came down from the belt (top at 50 mm) to the table: a cube on it is at 12.5 mm
        assert lowest < scene.CUBE_SIZE
        assert b.getBasePositionAndOrientation(body)[0][2] < -1  # collected: parked far below
        assert lowest > -0.005  # and it never went through the table
    finally:
        world.close()


@pytest.mark.parametrize("hz", [240, 960])
def test_pan_tracks_its_planned_profile_exactly_and_stops_one_step_after_it(hz):
    """A free sweep in a private client: the pan is on the planned trapezoid at every step's
    end (the controller commands the reference's mean velocity over the step; with the
    velocity at the step's end it lagged by 1.4 mrad), a step lands on the profile's end and
    the arm is at rest one step later, at either rate."""
    from bullet_sim.arm import SWEEP_ACCEL, SWEEP_DECEL, PusherArm, trapezoid
    from bullet_sim.client import PhysicsClient
    from bullet_sim.sweep import rest_offset, step_length
    from urdf import URDF_DIR

    dt = round(1e9 / hz)
    client = PhysicsClient(dt / 1e9)
    try:
        arm = PusherArm(client, str(URDF_DIR / "ur5_pusher.urdf"), 0.55)
        offset = rest_offset(VELOCITY_LIMIT)
        arm.place_at_rest(1, offset)
        arm.start_sweep(VELOCITY_LIMIT, offset, 0)
        t0, q0, dist, omega = arm.profile
        end = arm.profile_end_ns()
        t, errors, at_rest = 0, [], None
        while t < end + 4 * dt:
            h = step_length(t, dt, end)
            arm.track(t + h, t)
            arm.hold_for_step(h / 1e9)
            client.step() if h == dt else client.step_for(h / 1e9)
            t += h
            q_ref = trapezoid(abs(dist), omega, SWEEP_ACCEL, SWEEP_DECEL, t / 1e9)[0]
            pan = client.joint_states(arm.body, arm.joints[:1])[0][0]
            errors.append(abs(pan - (q0 + np.sign(dist) * q_ref)))
            if at_rest is None and arm.settled(1e-5, 1e-3):
                at_rest = t
    finally:
        client.close()
    assert max(errors) < 1e-6
    assert at_rest is not None and end < at_rest <= end + dt


def test_free_sweeps_stop_within_a_step_of_their_profile_under_the_paper_timing():
    """Under the default timing a PushArm that meets nothing leaves the arm at rest ~57 ms
    after its midpoint (docs/bullet.md, "A real stop"): at most 12 ms after the PushArm ends,
    against ~35 ms with the lagging controller."""
    world = BulletConveyor(ConveyorConfig())
    stops = []
    place = world.arm.place_at_rest

    def record(side, offset, command_hold=True):
        if not command_hold:
            stops.append(world.clock.t_ns)
        return place(side, offset, command_hold)

    world.arm.place_at_rest = record
    try:
        over = []
        for _ in range(30):
            world.step(0)
            before = len(stops)
            result = world.step(2)
            world.step(0)  # the braking ends during the next action
            assert len(stops) == before + 1  # this sweep's stop, and only one
            if result.reward < 0:  # it met nothing
                over.append((stops[-1] - result.end_ns) / 1e6)
    finally:
        world.close()
    assert len(over) >= 10
    assert max(over) <= 12.0


def test_a_pusharm_that_starts_while_the_arm_still_brakes_starts_from_where_it_is():
    """SPEC, "The PyBullet arm inside a PushArm": the return may end during the next action,
    and a PushArm that starts before it has ended starts from the arm's state, integrated:
    the new sweep's profile begins at the pan's current angle and nothing places the arm.
    Under the paper's 100 ms PushArms the arm is at rest again when the next sweep starts
    (none of 200 PushArm-after-PushArm sweeps began moving); at 97 ms, just above the
    96.4 ms the sweep needs, about half do."""
    world = BulletConveyor(
        ConveyorConfig(action_durations_ns=(100_000_000, 100_000_000, 97_000_000))
    )
    arm = world.arm
    starts = []
    start_sweep = arm.start_sweep

    def record(omega, rest_offset, t_ns=None):
        q = arm.joint_state()[1]
        moving = world.clock.arm_moving
        start_sweep(omega, rest_offset, t_ns)
        assert arm.joint_state()[1] == q  # starting a sweep moves nothing
        starts.append((moving, q, arm.profile))

    arm.start_sweep = record
    try:
        for _ in range(60):
            world.step(2)
    finally:
        world.close()
    moving = [(q, profile) for was_moving, q, profile in starts if was_moving]
    assert len(starts) == 60
    assert len(moving) >= 10  # PushArms that began while the arm was still braking
    for q, (_, q0, _, _) in moving:
        assert q0 == q[0]  # the pan's profile starts at its angle then
