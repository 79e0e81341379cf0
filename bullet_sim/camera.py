"""The synthetic camera over zone C_c: TinyRenderer images and block detection from them.

A pinhole camera ``CAMERA_HEIGHT`` above the belt looks straight down at the centre of C_c;
image columns run along the belt (+x). Blocks are found in the RGB image: a pixel shows a cube
when its red exceeds its green and blue by ``RED_MARGIN`` (the red cubes on the black belt;
:meth:`ZoneCamera.detect_rgb`); runs of such columns are cubes. The segmentation mask (which
body each pixel shows) is the test oracle only (:meth:`ZoneCamera.detect`; the two agree on
every image of ``tests/test_bullet_world.py``). A cube seen off the optical axis shows one
side face as well as its top face, so its centre is recovered from the *outer* edge of its
silhouette (the edge farther from the axis, which always belongs to the top face, at a known
depth), or from both edges when the cube straddles the axis. A cube cut by the image border
is not detected (its centre is then more than half a space outside C_c anyway).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from bullet_sim.client import PhysicsClient
from urdf import scene

RASTER_BIAS_PX = 1.0
#: the light the zone camera's frames are lit by: TinyRenderer's own default for a z-up scene.
#: Given with every frame, because a light direction that any frame gives (the overview
#: camera's, :mod:`bullet_sim.overview`) stays the renderer's from then on
LIGHT_DIRECTION = (-50.0, 30.0, 100.0)
#: a pixel is a cube's when its red channel exceeds green and blue by this much: cube pixels
#: are (129..202, 15..23, 15..23) as shaded by TinyRenderer, the belt (23, 23, 23)
RED_MARGIN = 50


@dataclass(frozen=True)
class Detection:
    body: int
    x: float  # world x of the cube centre, m


class ZoneCamera:
    """Renders the camera zone on demand (only when an action looks)."""

    def __init__(
        self,
        client: PhysicsClient,
        centre_x: float,
        half_span_m: float,
        width_px: int = 64,
        height_px: int = 32,
    ) -> None:
        self.client = client
        self.width, self.height = width_px, height_px
        self.centre_x = centre_x
        b = client.bullet
        eye_z = scene.BELT_TOP_Z + scene.CAMERA_HEIGHT
        self.view = b.computeViewMatrix(
            (centre_x, 0.0, eye_z), (centre_x, 0.0, scene.BELT_TOP_Z), (0.0, 1.0, 0.0)
        )
        tan_h = half_span_m / scene.CAMERA_HEIGHT
        tan_v = tan_h * height_px / width_px
        self.projection = b.computeProjectionMatrixFOV(
            math.degrees(2 * math.atan(tan_v)), width_px / height_px, 0.05, 2.0
        )
        self.fx = (width_px / 2) / tan_h
        self.fy = (height_px / 2) / tan_v
        self.top_depth = scene.CAMERA_HEIGHT - scene.CUBE_SIZE  # camera to the cubes' top face
        self.frames = 0
        self._background: np.ndarray | None = None
        self._hidden: list[tuple[int, int, tuple[float, ...]]] = []

    def move_to(self, centre_x: float) -> None:
        """Look down at ``centre_x`` from now on (a case that moves the camera zone). The
        painted background stays: the belt under the view looks the same along its length
        (``tests/test_change_cases.py`` compares a moved frame with a fully rasterized one)."""
        self.centre_x = centre_x
        eye_z = scene.BELT_TOP_Z + scene.CAMERA_HEIGHT
        self.view = self.client.bullet.computeViewMatrix(
            (centre_x, 0.0, eye_z), (centre_x, 0.0, scene.BELT_TOP_Z), (0.0, 1.0, 0.0)
        )

    def paint_static_background(self, parts: list[tuple[int, int]]) -> None:
        """Render the view once now (nothing else in it), then stop rasterizing ``parts``
        (body, link) and paint their pixels from that frame instead.

        The belt fills the whole view and never changes its look; rasterizing it costs two
        thirds of a frame in TinyRenderer. Pixels where nothing else is drawn are taken from
        the reference frame, so images are the same (``tests/test_bullet_world.py``).
        """
        rgb, _ = self.capture()
        # RGBA words (alpha unused) for capture()'s fill
        self._background = np.dstack([rgb, np.zeros_like(rgb[:, :, :1])]).view(np.uint32)[:, :, 0]
        b = self.client.bullet
        for body, link in parts:
            rgba = (
                b.getVisualShapeData(body)[0][7]
                if link < 0
                else next(v[7] for v in b.getVisualShapeData(body) if v[1] == link)
            )
            self._hidden.append((body, link, tuple(rgba)))
            b.changeVisualShape(body, link, rgbaColor=(*rgba[:3], 0.0))

    def cull_if_unseen(self, body: int) -> bool:
        """Stop rasterizing ``body`` if it is outside the view (TinyRenderer has no frustum
        culling and transforms every triangle): checked by rendering with and without it.
        Returns whether it was culled."""
        b = self.client.bullet
        with_it, seg = self.capture()
        if body in np.unique(seg):
            return False
        links = range(-1, b.getNumJoints(body))
        colours = {v[1]: tuple(v[7]) for v in b.getVisualShapeData(body)}
        for link in links:
            if link in colours:
                b.changeVisualShape(body, link, rgbaColor=(*colours[link][:3], 0.0))
        without, _ = self.capture()
        if not np.array_equal(with_it, without):
            for link in links:
                if link in colours:
                    b.changeVisualShape(body, link, rgbaColor=colours[link])
            return False
        self._hidden.extend((body, link, colours[link]) for link in links if link in colours)
        return True

    def show_all(self) -> None:
        """Rasterize everything again (undo :meth:`paint_static_background`)."""
        for body, link, rgba in self._hidden:
            self.client.bullet.changeVisualShape(body, link, rgbaColor=rgba)
        self._hidden = []
        self._background = None

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels, ROS convention (pixel centres at integers)."""
        return (self.fx, self.fy, (self.width - 1) / 2, (self.height - 1) / 2)

    def capture(self) -> tuple[np.ndarray, np.ndarray]:
        """(RGB uint8 (H, W, 3), segmentation mask (H, W) of body ids)."""
        b = self.client.bullet
        _, _, rgba, _, seg = b.getCameraImage(
            self.width,
            self.height,
            self.view,
            self.projection,
            shadow=0,
            lightDirection=LIGHT_DIRECTION,
            renderer=b.ER_TINY_RENDERER,
        )
        self.frames += 1
        h, w = self.height, self.width
        seg = np.reshape(seg, (h, w))
        rgba = np.ascontiguousarray(np.reshape(rgba, (h, w, 4)), dtype=np.uint8)
        if self._background is not None:
            # each RGBA pixel as one 32-bit word: the background fills the empty pixels in
            # one pass over 3,072 words (a boolean index over the (H, W, 3) bytes cost more
            # than rendering the frame)
            packed = np.where(seg < 0, self._background, rgba.view(np.uint32)[:, :, 0])
            rgba = packed.view(np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(rgba[:, :, :3]), seg

    def _column_to_x(self, column_edge: float) -> float:
        """World x on the cubes' top plane of a column boundary (0 = left image border)."""
        return self.centre_x + (column_edge - self.width / 2) / self.fx * self.top_depth

    def detect_rgb(
        self,
        rgb: np.ndarray,
        rng: np.random.Generator | None = None,
        edge_noise_px: float = 0.0,
        miss_probability: float = 0.0,
    ) -> list[float]:
        """World x of the centre of every cube fully inside the RGB image, left to right."""
        r = rgb[:, :, 0].astype(np.int16)
        cube = (r - np.maximum(rgb[:, :, 1], rgb[:, :, 2]).astype(np.int16)) > RED_MARGIN
        # the runs of columns with a cube pixel: where the padded column mask changes
        cols = np.concatenate(([False], cube.any(axis=0), [False]))
        edges = np.flatnonzero(cols[1:] != cols[:-1])
        out = []
        for start, stop in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True):
            x = self._centre(start, stop - 1, rng, edge_noise_px, miss_probability)
            if x is not None:
                out.append(x)
        return out

    def detect(
        self,
        seg: np.ndarray,
        bodies: Iterable[int],
        rng: np.random.Generator | None = None,
        edge_noise_px: float = 0.0,
        miss_probability: float = 0.0,
    ) -> list[Detection]:
        """Cubes (among ``bodies``) fully inside the image, with their centre's world x, from
        the segmentation mask (ground truth: the test oracle of :meth:`detect_rgb`)."""
        out = []
        for body in bodies:
            cols = np.flatnonzero((seg == body).any(axis=0))
            if not len(cols):
                continue  # not in view
            x = self._centre(int(cols[0]), int(cols[-1]), rng, edge_noise_px, miss_probability)
            if x is not None:
                out.append(Detection(body, x))
        return out

    def _centre(
        self,
        lo: int,
        hi: int,
        rng: np.random.Generator | None,
        edge_noise_px: float,
        miss_probability: float,
    ) -> float | None:
        """A cube's centre from its silhouette's first and last columns (None if it is cut by
        the image border, or missed)."""
        half = scene.CUBE_SIZE / 2
        if lo == 0 or hi == self.width - 1:
            return None  # cut by the image border
        # silhouette edges in column units; TinyRenderer rasterizes a silhouette one
        # pixel to the right of the ideal pinhole projection on average (measured:
        # bias +1.0 px, spread +-1 px), so the edges are shifted back by one pixel
        left, right = float(lo) - RASTER_BIAS_PX, float(hi + 1) - RASTER_BIAS_PX
        if rng is not None and edge_noise_px > 0:
            left += rng.normal(0.0, edge_noise_px)
            right += rng.normal(0.0, edge_noise_px)
        if rng is not None and miss_probability > 0 and rng.random() < miss_probability:
            return None
        x_left, x_right = self._column_to_x(left), self._column_to_x(right)
        if x_left > self.centre_x:  # right of the axis: the right edge is the top face's
            x = x_right - half
        elif x_right < self.centre_x:
            x = x_left + half
        else:
            x = (x_left + x_right) / 2
        return x
