"""Pictures of a task as it runs: what ``env.render()``, ``habitbench render`` and the ROS
markers show.

* :func:`make_renderer`: a frame source for a task backend. The PyBullet conveyor gets its
  overview camera (:class:`bullet_sim.overview.OverviewCamera`: arm, belt and cubes from a
  3/4 view, TinyRenderer); the reference conveyor a drawing in numpy (the belt, its blocks,
  the zones C_c and C_a, the last action); any other task a strip of its recent actions.
  Nothing is built before the first frame.
* :func:`scene_of`: the cubes on the belt and the zones, in metres in the world frame (the
  arm's ``base_link``), for any conveyor backend (the ROS sim's ``MarkerArray``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: default (width, height) of a frame, pixels
DEFAULT_SIZE = (480, 320)

_BG = np.array((236, 238, 241), np.uint8)
_BELT = np.array((40, 40, 44), np.uint8)
_CUBE = np.array((200, 30, 30), np.uint8)
_CAMERA_ZONE = np.array((70, 130, 200), np.uint8)
_ARM_ZONE = np.array((230, 140, 40), np.uint8)
_ACTION_COLOURS = (
    (150, 150, 150),
    (70, 130, 200),
    (230, 140, 40),
    (120, 180, 90),
    (170, 110, 190),
    (90, 170, 170),
)


def is_bullet(task: Any) -> bool:
    """Is ``task`` a PyBullet world (known without importing pybullet)?"""
    return type(task).__module__.startswith("bullet_sim.")


def _is_conveyor(task: Any) -> bool:
    cfg = getattr(task, "config", None)
    return hasattr(task, "blocks_on_belt") and all(
        hasattr(cfg, a) for a in ("belt_length", "camera_zone", "arm_zone")
    )


class Renderer:
    """Frames of one task instance; ``frame(action)`` draws it now (``action``: the index of
    the action just executed, or None)."""

    def __init__(self, task: Any, size: tuple[int, int] = DEFAULT_SIZE) -> None:
        width, height = (int(v) for v in size)
        if width < 16 or height < 16:
            raise ValueError(f"a frame needs at least 16 x 16 pixels, got {width} x {height}")
        self.task = task
        self.width, self.height = width, height
        self._camera: Any = None
        self._history: list[int] = []

    def frame(self, action: int | None = None) -> np.ndarray:
        """An RGB ``(height, width, 3)`` uint8 frame of the task now."""
        if action is not None:
            self._history.append(int(action))
        if is_bullet(self.task):
            if self._camera is None:
                from bullet_sim.overview import OverviewCamera

                self._camera = OverviewCamera(self.task, self.width, self.height)
            return self._camera.render()
        if _is_conveyor(self.task):
            return draw_conveyor(self.task, self.width, self.height, action)
        return draw_actions(
            self._history, len(getattr(self.task, "actions", ())) or 1, self.width, self.height
        )

    def reset(self) -> None:
        self._history = []


def make_renderer(task: Any, size: tuple[int, int] = DEFAULT_SIZE) -> Renderer:
    return Renderer(task, size)


def draw_conveyor(task: Any, width: int, height: int, action: int | None) -> np.ndarray:
    """The reference conveyor drawn from above: the belt (left to right, spawn to bin), its
    blocks, C_c (blue) and C_a (orange), stronger for the zone the last action used (LC
    looks at C_c, PA sweeps C_a: a paddle across the belt)."""
    cfg = task.config
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _BG
    margin = max(4, width // 24)
    scale = (width - 2 * margin) / float(cfg.belt_length)  # pixels per space
    top, bottom = int(height * 0.38), int(height * 0.62)

    def px(position: float) -> int:
        return int(round(margin + position * scale))

    img[top:bottom, px(0.0) : px(cfg.belt_length)] = _BELT
    names = tuple(getattr(task, "actions", ()))
    acted = names[action] if action is not None and action < len(names) else None
    for zone, colour, name in (
        (cfg.camera_zone, _CAMERA_ZONE, "LC"),
        (cfg.arm_zone, _ARM_ZONE, "PA"),
    ):
        lo, hi = px(zone[0]), px(zone[1])
        strong = acted == name
        band = slice(top - max(3, height // 16), top) if not strong else slice(0, top)
        img[band, lo:hi] = colour if strong else (colour // 2 + _BG // 2)
        img[bottom : bottom + max(3, height // 16), lo:hi] = colour
    half = max(2, int(scale * 0.25))
    mid = (top + bottom) // 2
    for _, position in task.blocks_on_belt():
        x = px(position)
        img[max(mid - half, 0) : mid + half, max(x - half, 0) : x + half] = _CUBE
    if acted == "PA":  # the paddle across the belt at C_a's centre
        x = px(sum(cfg.arm_zone) / 2)
        img[top - 4 : bottom + 4, max(x - 1, 0) : x + 2] = _ARM_ZONE
    return img


def draw_actions(
    history: Sequence[int], n_actions: int, width: int, height: int, cells: int = 40
) -> np.ndarray:
    """Any task: its last ``cells`` actions as coloured cells, one row per action."""
    img = np.empty((height, width, 3), np.uint8)
    img[:] = _BG
    row_h = height // max(n_actions, 1)
    cell_w = max(1, width // cells)
    for k, a in enumerate(history[-cells:]):
        colour = _ACTION_COLOURS[a % len(_ACTION_COLOURS)]
        img[a * row_h + 1 : (a + 1) * row_h - 1, k * cell_w : (k + 1) * cell_w - 1] = colour
    return img


@dataclass(frozen=True)
class Scene:
    """What a viewer draws of the conveyor now, in metres in the world frame."""

    #: (x, y, z, qx, qy, qz, qw) of every cube on the belt
    cubes: tuple[tuple[float, ...], ...]
    camera_zone: tuple[float, float]  # x range of C_c, m
    arm_zone: tuple[float, float]  # x range of C_a, m
    belt: tuple[float, float]  # x range of the belt, m
    belt_width: float
    belt_top: float  # z of the belt's surface
    cube_size: float


def scene_of(task: Any) -> Scene | None:
    """The conveyor's scene now (None: not a conveyor)."""
    if not (_is_conveyor(task) or is_bullet(task)):
        return None
    from urdf import scene as S

    cfg = task.config
    space = cfg.space_length_m

    def x(position: float) -> float:
        return S.BELT_START_X + position * space

    if is_bullet(task):
        from bullet_sim.overview import cube_poses

        cubes = tuple((*p.position, *p.orientation) for p in cube_poses(task))
    else:
        z = S.BELT_TOP_Z + S.CUBE_SIZE / 2
        cubes = tuple((x(p), 0.0, z, 0.0, 0.0, 0.0, 1.0) for _, p in task.blocks_on_belt())
    return Scene(
        cubes=cubes,
        camera_zone=(x(cfg.camera_zone[0]), x(cfg.camera_zone[1])),
        arm_zone=(x(cfg.arm_zone[0]), x(cfg.arm_zone[1])),
        belt=(x(0.0), x(cfg.belt_length)),
        belt_width=S.BELT_WIDTH,
        belt_top=S.BELT_TOP_Z,
        cube_size=S.CUBE_SIZE,
    )


def robot_description(task: Any) -> str | None:
    """The URDF text of the robot a PyBullet world loads (the ``urdf`` package's arm; None
    for a backend without a robot model)."""
    if not is_bullet(task):
        return None
    from urdf import ARM, urdf_path

    return urdf_path(ARM).read_text()
