"""An overview camera of the PyBullet conveyor world: arm, belt, stand and cubes from a fixed
3/4 view, for people (``env.render()``, ``habitbench render``, the README's pictures), never
for the robot's perception (that is :class:`bullet_sim.camera.ZoneCamera`).

It takes the world (:class:`bullet_sim.conveyor_world.BulletConveyor`) through its public
attributes only (``client``, ``arm.body``, ``belt_body``, ``stand_body``, ``cubes``,
``sim_time_ns``) and leaves the world exactly as it found it, so that rendering never changes
a run (``tests/test_render.py`` checks a rendered run against an unrendered one):

* the zone camera stops rasterizing the belt, arm and stand (their visuals made transparent,
  :meth:`ZoneCamera.paint_static_background`); for one overview frame they are made opaque
  again, then transparent again;
* while the world is quiescent the riding cubes are not moved by physics (the clock jumps
  and they are placed when something needs them): for one frame they are placed where the
  belt puts them now, then put back where they were, pose and velocity.

Nothing is built until the first frame: a world that is never rendered pays nothing.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

#: the default frame size (width, height), pixels
DEFAULT_SIZE = (480, 320)
#: what is drawn where no body of the scene is (a light grey floor)
BACKGROUND = (222, 224, 228)


@dataclass(frozen=True)
class View:
    """Where the overview camera looks from (PyBullet's yaw/pitch/distance convention)."""

    target: tuple[float, float, float] = (0.42, 0.0, 0.2)
    distance_m: float = 0.9
    yaw_deg: float = 50.0
    pitch_deg: float = -32.0
    fov_deg: float = 50.0


@dataclass(frozen=True)
class CubePose:
    """A cube in the world frame (the arm's ``base_link``)."""

    body: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  # x, y, z, w
    riding: bool  # carried by the belt (else: released to full dynamics by the paddle)


def _bodies(world: Any) -> list[int]:
    return [world.belt_body, world.stand_body, world.arm.body]


@contextmanager
def _visible(world: Any) -> Iterator[None]:
    """The belt, stand and arm drawn (opaque) for the duration, then as they were."""
    b = world.client.bullet
    hidden = []
    for body in _bodies(world):
        for shape in b.getVisualShapeData(body):
            link, rgba = shape[1], tuple(shape[7])
            if rgba[3] < 1.0:
                hidden.append((body, link, rgba))
                b.changeVisualShape(body, link, rgbaColor=(*rgba[:3], 1.0))
    try:
        yield
    finally:
        for body, link, rgba in hidden:
            b.changeVisualShape(body, link, rgbaColor=rgba)


@contextmanager
def posed(world: Any) -> Iterator[None]:
    """Every riding cube where the belt puts it at ``world.sim_time_ns`` for the duration;
    afterwards each is put back exactly where it was (pose and velocity)."""
    c, cubes = world.client, world.cubes
    bodies = list(cubes.carried.values())
    saved = [(body, c.get_pose(body), c.get_velocity(body)) for body in bodies]
    cubes.pin_carried(world.sim_time_ns)
    try:
        yield
    finally:
        for body, (pos, orn), (lin, ang) in saved:
            c.set_pose(body, pos, orn)
            c.set_velocity(body, lin, ang)


def cube_poses(world: Any) -> list[CubePose]:
    """The cubes on the belt now (riding, and released ones not yet resolved), in the world
    frame."""
    c, cubes = world.client, world.cubes
    with posed(world):
        riding = [(body, True) for body in cubes.carried.values()]
        free = [(body, False) for body in cubes.free]
        out = []
        for body, is_riding in riding + free:
            pos, orn = c.get_pose(body)
            out.append(CubePose(body, tuple(pos), tuple(orn), is_riding))
    return out


class OverviewCamera:
    """TinyRenderer images of the whole scene from a fixed 3/4 view.

    Args:
        world: a :class:`~bullet_sim.conveyor_world.BulletConveyor`.
        width, height: frame size in pixels.
        view: where the camera looks from.
    """

    def __init__(
        self,
        world: Any,
        width: int = DEFAULT_SIZE[0],
        height: int = DEFAULT_SIZE[1],
        view: View | None = None,
    ) -> None:
        if int(width) < 16 or int(height) < 16:
            raise ValueError(
                f"an overview frame needs at least 16 x 16 pixels, got {width} x {height}"
            )
        self.world = world
        self.width, self.height = int(width), int(height)
        self.view = view or View()
        b = world.client.bullet
        v = self.view
        self._view = b.computeViewMatrixFromYawPitchRoll(
            list(v.target), v.distance_m, v.yaw_deg, v.pitch_deg, 0.0, 2
        )
        self._projection = b.computeProjectionMatrixFOV(
            v.fov_deg, self.width / self.height, 0.02, 5.0
        )
        self.frames = 0

    def render(self) -> np.ndarray:
        """The scene now, as an RGB ``(height, width, 3)`` uint8 array."""
        b = self.world.client.bullet
        world = self.world
        with _visible(world), posed(world):
            _, _, rgba, _, seg = b.getCameraImage(
                self.width,
                self.height,
                self._view,
                self._projection,
                shadow=0,
                lightDirection=[0.4, -0.6, 1.0],
                renderer=b.ER_TINY_RENDERER,
            )
        self.frames += 1
        rgb = np.ascontiguousarray(
            np.reshape(np.asarray(rgba, dtype=np.uint8), (self.height, self.width, 4))[:, :, :3]
        )
        seg = np.reshape(np.asarray(seg), (self.height, self.width))
        # the spare cubes parked off the belt are not part of the scene a person looks at
        shown = [*_bodies(world), *world.cubes.carried.values(), *world.cubes.free]
        rgb[~np.isin(seg, shown)] = BACKGROUND
        return rgb
