"""A Kalman belt tracker: the belt speed estimated from the camera's block detections.

State ``[x, v]``: the position (spaces) of the tracked block and the belt speed (spaces/s),
constant-velocity model with white-noise acceleration (filterpy). A block is followed by its
identity in the segmentation mask; when the tracked block is no longer seen the filter
re-acquires a visible one (its position becomes the new ``x``, uncorrelated with ``v``), so
the speed estimate is carried across blocks. Each re-sighting is a measurement whose
innovation tests the speed estimate: after a speed shift the *normalized innovation*
``y / sqrt(S)`` leaves its N(0, 1) band, which a change-aware meta-controller can use.

The identities come from the images alone (:class:`CubeLabeller`), as a vision pipeline's
tracker would give them: the tracker and what labels its sightings stay together here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from tasks.base import NS_PER_S

#: identities of detected cubes (:class:`CubeLabeller`): the fastest belt the tracker follows
#: (spaces/s) and the detection error tolerated (spaces)
MAX_BELT_SPEED = 20.0
LABEL_TOLERANCE = 0.05


class CubeLabeller:
    """Identities of the cubes a camera detects, frame after frame."""

    def __init__(self) -> None:
        self._last_frame: tuple[int, list[tuple[int, float]]] = (0, [])
        self._next_label = 0

    def label(self, t_ns: int, xs: Sequence[float]) -> list[tuple[int, float]]:
        """Give each cube detected at ``t_ns`` (belt positions, left to right) an identity:
        the one it had in the previous frame if it can be the same cube (at most
        ``MAX_BELT_SPEED`` x dt downstream of it, and not upstream by more than
        ``LABEL_TOLERANCE``; belts run one way), else a new one."""
        prev_t, prev = self._last_frame
        dt = (t_ns - prev_t) / NS_PER_S
        out: list[tuple[int, float]] = []
        free = list(prev)
        for x in xs:
            match = None
            for label, x_prev in free:
                if -LABEL_TOLERANCE <= x - x_prev <= MAX_BELT_SPEED * dt + LABEL_TOLERANCE:
                    match = (label, x_prev)
                    break
            if match is None:
                self._next_label += 1
                label = self._next_label
            else:
                free.remove(match)
                label = match[0]
            out.append((label, x))
        self._last_frame = (t_ns, out)
        return out


class BeltTracker:
    """Estimate of the belt speed from (time, block, position) sightings."""

    def __init__(
        self,
        position_std: float = 0.02,
        accel_std: float = 20.0,
        initial_speed: float = 0.0,
        initial_speed_std: float = 10.0,
        max_gap_s: float = 1.0,
    ) -> None:
        self.position_var = position_std**2
        self.accel_var = accel_std**2
        self.initial_speed = initial_speed
        self.initial_speed_var = initial_speed_std**2
        self.max_gap_s = max_gap_s
        self.reset()

    def reset(self) -> None:
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x = np.array([[0.0], [self.initial_speed]])
        kf.P = np.diag([self.position_var, self.initial_speed_var])
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[self.position_var]])
        self.kf = kf
        self.tracked: int | None = None
        self.last_t_s = 0.0
        self.updates = 0
        self.innovation = 0.0  # normalized innovation of the last update
        self.nis = 0.0

    @property
    def estimate(self) -> tuple[float, float]:
        """(speed, variance) of the belt speed, spaces/s."""
        return float(self.kf.x[1, 0]), float(self.kf.P[1, 1])

    def observe(self, t_s: float, sightings: Sequence[tuple[int, float]]) -> float | None:
        """Feed one frame's ``(block id, position)`` sightings; return the normalized
        innovation if the frame updated the speed, else ``None``."""
        if not sightings:
            return None
        seen = dict(sightings)
        dt = t_s - self.last_t_s
        if self.tracked in seen and 0 < dt <= self.max_gap_s:
            kf = self.kf
            kf.F = np.array([[1.0, dt], [0.0, 1.0]])
            kf.Q = Q_discrete_white_noise(dim=2, dt=dt, var=self.accel_var)
            kf.predict()
            kf.update(seen[self.tracked])
            s = float(kf.S[0, 0])
            self.innovation = float(kf.y[0, 0]) / math.sqrt(s)
            self.nis = self.innovation**2
            self.last_t_s = t_s
            self.updates += 1
            return self.innovation
        # (re-)acquire the most upstream visible block: it stays in view the longest
        body, x = min(sightings, key=lambda s: s[1])
        self.tracked = body
        self.kf.x[0, 0] = x
        self.kf.P[0, 0] = self.position_var
        self.kf.P[0, 1] = self.kf.P[1, 0] = 0.0
        if dt > 0:  # the speed estimate ages while no block is followed
            self.kf.P[1, 1] += self.accel_var * dt
        self.last_t_s = t_s
        return None
