"""A video of a recorded run: the run replayed from its bag and drawn decision by decision.

The replay is deterministic and needs no controller: the bag's run info holds the run's spec
(task, backend, case, ``task.*`` settings, seed), so the world is rebuilt as the run built
it (:class:`habitbench.loop.episode.Episode`), and the bag's recorded actions and decision
latencies are applied to it in order. Every replayed reward is checked against the recorded
one: a world that does not reproduce the run (another physics version, a bag of another
habitbench) stops the replay with an error naming the first decision that differs, never a
silently wrong video.

Each frame is the world at the end of one decision (:class:`habitbench.loop.render.Renderer`) with
the decision index, the chosen expert, the action and the cumulative reward written over it.
GIFs are written by Pillow, MP4s by ffmpeg (``imageio-ffmpeg``), both through imageio.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from habitbench.errors import ConfigError, HabitbenchError

FORMATS = (".gif", ".mp4")
#: a replayed reward may differ from the recorded one by this much (float round trip)
REWARD_TOLERANCE = 1e-9


class ReplayDiverged(HabitbenchError):
    """The rebuilt world does not reproduce the recorded run."""


@dataclass(frozen=True)
class Frame:
    index: int  # decision index in the run (0-based)
    image: np.ndarray  # RGB (H, W, 3) uint8, the overlay drawn on it
    action: str
    expert: str
    cumulative_reward: float


def bag_of(path: str | Path) -> Path:
    """A run directory's ``run.bag``, or the bag itself."""
    path = Path(path)
    return path / "run.bag" if path.is_dir() else path


def check_output(out: str | Path) -> Path:
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise ConfigError(f"--out {out}: the video must end in {' or '.join(FORMATS)}")
    if out.exists():
        raise ConfigError(f"--out {out} exists; choose a new file (nothing overwritten)")
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: no directory {out.parent}")
    return out


class Replay:
    """A recorded run, rebuilt from its bag and ready to be stepped through.

    Args:
        bag: the run's bag.
        size: frame (width, height), pixels.
    """

    def __init__(self, bag: str | Path, size: tuple[int, int] = (480, 320)) -> None:
        from recording import read_whole_run
        from recording import topics as T

        # the one check of every reader: a bag analyze refuses is refused here alike
        self.record = rec = read_whole_run(bag_of(bag), topics=(T.ACTION, T.EXPERT, T.LATENCY))
        spec = dict(rec.info.get("spec") or {})
        if not spec:
            raise ConfigError(
                f"{rec.path}: the bag holds no run spec ({T.RUN_INFO}); it cannot be replayed"
            )
        self.spec = spec
        self.size = size
        self.decisions = rec.decisions
        if "" in rec.actions or len(rec.actions) < rec.decisions:
            raise ConfigError(f"{rec.path}: the bag lacks executed actions ({T.ACTION})")

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Frames of decisions ``start`` to ``stop`` (exclusive; default: the run's end)."""
        from habitbench.loop.episode import Episode
        from habitbench.loop.render import Renderer

        rec, spec = self.record, self.spec
        stop = self.decisions if stop is None else stop
        if not 0 <= start < stop <= self.decisions:
            raise ConfigError(
                f"decision window [{start}, {stop}) is not within the run's "
                f"{self.decisions} decisions"
            )
        settings = {
            k.split(".", 1)[1]: v
            for k, v in dict(spec.get("sets") or {}).items()
            if k.startswith("task.")
        }
        episode = Episode(
            str(spec.get("task", "conveyor")),
            str(spec.get("backend", "reference")),
            str(spec.get("case", "regular")),
            settings,
            int(spec.get("seed", 0)),
            None,
            images=False,
        )
        try:
            episode.begin()
            renderer = Renderer(episode.task, self.size)
            names = list(episode.actions)
            total = 0.0
            for i in range(stop):
                try:
                    action = names.index(rec.actions[i])
                except ValueError:
                    raise ReplayDiverged(
                        f"decision {i}: the bag's action {rec.actions[i]!r} "
                        f"is not one of the task's {names}"
                    ) from None
                step = episode.step(action, float(rec.latencies[i]))
                reward = float(step.result.reward)
                if abs(reward - rec.rewards[i]) > REWARD_TOLERANCE:
                    raise ReplayDiverged(
                        f"decision {i}: the rebuilt world gave reward {reward:g}, the bag "
                        f"recorded {rec.rewards[i]:g}; this habitbench does not reproduce "
                        "the run"
                    )
                total += reward
                if step.result.terminal:
                    episode.next_trial()
                if i >= start:
                    image = renderer.frame(action)
                    yield Frame(
                        i,
                        overlay(image, i, rec.experts[i], rec.actions[i], total),
                        rec.actions[i],
                        rec.experts[i],
                        total,
                    )
        finally:
            episode.close()


def overlay(
    image: np.ndarray, index: int, expert: str, action: str, cumulative_reward: float
) -> np.ndarray:
    """The frame with a caption bar: decision, expert, action, cumulative reward."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = image.shape[:2]
    size = max(9, min(18, w // 34))
    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    font = ImageFont.load_default(size=size)
    bar = size + 8
    draw.rectangle((0, 0, w, bar), fill=(20, 20, 24))
    text = (
        f"decision {index}   expert {expert or '?'}   action {action}   "
        f"reward {cumulative_reward:+.2f}"
    )
    draw.text((6, 4), text, fill=(245, 245, 245), font=font)
    return np.asarray(pil)


def write_video(
    frames: Iterator[Frame], out: str | Path, fps: float, total: int, progress: bool = False
) -> int:
    """Encode ``frames`` into ``out`` (GIF by Pillow, MP4 by ffmpeg); returns the frame
    count. A failed render leaves no partial file behind."""
    import imageio.v2 as iio

    out = Path(out)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    if out.suffix.lower() == ".gif":
        writer = iio.get_writer(tmp, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
    else:
        writer = iio.get_writer(
            tmp,
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=16,
            ffmpeg_log_level="error",
        )
    bar = _progress(total, progress)
    n = 0
    try:
        with writer:
            for frame in frames:
                writer.append_data(frame.image)
                n += 1
                if bar is not None:
                    bar.update(1)
        os.replace(tmp, out)
    finally:
        if bar is not None:
            bar.close()
        if tmp.exists():
            tmp.unlink()
    return n


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc="render", unit="frame", file=sys.stderr, leave=False)


def render_run(
    bag: str | Path,
    out: str | Path,
    start: int = 0,
    stop: int | None = None,
    size: tuple[int, int] = (480, 320),
    fps: float = 10.0,
    progress: bool = False,
) -> int:
    """Replay the run in ``bag`` and write decisions ``[start, stop)`` to ``out``; returns
    the number of frames written (one per decision)."""
    out = check_output(out)
    replay = Replay(bag, size)
    stop = replay.decisions if stop is None else stop
    if not 0 <= start < stop <= replay.decisions:
        raise ConfigError(
            f"decision window --from {start} --to {stop} is not within the "
            f"run's {replay.decisions} decisions"
        )
    frames = replay.frames(start, stop)
    return write_video(frames, out, fps, stop - start, progress)
