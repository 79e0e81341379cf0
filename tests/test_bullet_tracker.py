"""The Kalman belt tracker: estimates the belt speed from sightings, flags a speed change."""

from __future__ import annotations

import pytest

from bullet_sim.tracker import BeltTracker


def test_converges_to_the_speed_of_sighted_blocks():
    tracker = BeltTracker(position_std=0.01, initial_speed=0.0, initial_speed_std=10.0)
    # one block seen every 0.1 s moving at 8 spaces/s, then the next block (re-acquired)
    for block, t0 in ((1, 0.0), (2, 0.5)):
        for k in range(4):
            t = t0 + 0.1 * k
            tracker.observe(t, [(block, 1.2 + 8.0 * (t - t0))])
    speed, variance = tracker.estimate
    assert speed == pytest.approx(8.0, abs=0.05)
    assert variance < 0.5
    assert tracker.updates == 6  # 3 re-sightings per block; first sightings only acquire


def test_first_update_by_hand():
    """Prior v ~ N(0, 10^2), x exact; a re-sighting 0.1 s later 0.8 spaces on.

    Predicted x = 0 + 0.1 v, with var(x) = 0.01 * 100 + q terms; the gain on v is close to
    1/dt, so v jumps to ~0.8 / 0.1 = 8 (shrunk slightly by the measurement noise)."""
    tracker = BeltTracker(position_std=0.01, accel_std=0.0, initial_speed_std=10.0)
    tracker.observe(0.0, [(7, 1.0)])
    z = tracker.observe(0.1, [(7, 1.8)])
    # S = P_xx = 0.01^2 (acquired x) + 0.1^2 * 100 + R 0.01^2 = 1.0002; y = 0.8
    assert z == pytest.approx(0.8 / 1.0002**0.5)
    # K_v = 0.1 * 100 / 1.0002; v = 0 + K_v * 0.8
    assert tracker.estimate[0] == pytest.approx(10.0 / 1.0002 * 0.8)


def test_speed_shift_gives_a_large_normalized_innovation():
    tracker = BeltTracker(position_std=0.01)
    t, x = 0.0, 1.2
    for _ in range(8):
        tracker.observe(t, [(1, x)])
        t, x = t + 0.1, x + 0.8
    steady = abs(tracker.innovation)
    tracker.observe(t, [(1, x + 0.52)])  # the belt now runs at 13.2: 0.52 space further on
    assert steady < 3 and abs(tracker.innovation) > 4


@pytest.mark.bullet
def test_world_tracker_from_camera_looks():
    from bullet_sim.conveyor_world import BulletConveyor
    from tasks.conveyor import ConveyorConfig

    world = BulletConveyor(ConveyorConfig())
    try:
        world.step(1, 1.5 / 8 - 0.049)  # block 0 at 1.5, then at 2.29: both in view
        result = world.step(1)
        assert result.info["signals"]["belt_updated"] == 1.0
        speed, _ = result.info["belt_estimate"]
        assert speed == pytest.approx(8.0, rel=0.05)
    finally:
        world.close()
