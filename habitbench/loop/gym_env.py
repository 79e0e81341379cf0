"""Gymnasium environments: every registered task, as ``habitbench/<task>-v0``.

One class, :class:`TaskEnv`, serves any task of the ``habitbench.tasks`` entry-point group
through the world half of the one loop (:class:`habitbench.loop.episode.Episode`): the task on a
backend, in one of its cases (whose scheduled changes apply as in ``habitbench run``), with
its Perception Module.

* Actions: ``Discrete(len(actions))``, in the task's action order.
* Observation: the Perception Module's state array, shaped by the plugin's
  :meth:`~tasks.base.TaskPlugin.observation`: ``MultiBinary`` (``int8``) when every element is
  0 or 1, else ``MultiDiscrete`` (``uint8``). The conveyor's is ``MultiBinary(16)``: its two
  8-element memories (``M_bs`` then ``M_bt``, element 0 newest).
* ``terminated`` on a terminal step (a trial-based task's trial ends) or once the task is
  finished; ``truncated`` after ``max_decisions`` decisions since the world began.
* ``reset(seed=s)`` builds the world with seed ``s`` (the seed of ``habitbench run --seed s``);
  ``reset()`` draws one from the env's generator. ``reset(options={"next_trial": True})``
  after a terminal step starts the next trial instead, the task's clock, trial count and case
  running on (so a trial-based task's whole session, devaluation included, is one run).
* ``info``: sim time, the step's perceptions, the backend's scalar extras (belt speed, trial)
  and the task's counters.

Rendering (Gymnasium's conventions: ``render_mode`` given to ``gymnasium.make``):

* ``"rgb_array"``: :meth:`TaskEnv.render` returns an RGB ``(H, W, 3)`` uint8 frame. The
  PyBullet backend: an overview camera of the arm, belt and cubes (a fixed 3/4 view,
  :mod:`bullet_sim.overview`); the reference conveyor: the belt drawn from above with its
  blocks, C_c, C_a and the last action (numpy); any other task: its recent actions.
  ``render_size=(W, H)`` sets the size (default 480 x 320).
* ``"human"``: the PyBullet backend runs in PyBullet's own window (``BulletConveyor(gui=True)``,
  the same physics); other backends show the frames above in a matplotlib window, updated
  after every ``reset`` and ``step`` at ``metadata["render_fps"]``. Refused at construction,
  saying what to do, where there is no display.
* ``None`` (default): nothing is built or drawn; the env costs what it did without rendering.

Each decision may cost sim time (``decision_time_s``, charged before the action, as in the
runner): an agent that thinks longer sees the world move on.

Ids are registered at ``import habitbench`` (:func:`register_envs`): ``habitbench/ConveyorPush-v0``
(the conveyor, as before) and one per registered task. A task a package registers later is
added by calling :func:`habitbench.register_envs` again.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from tasks.base import ObservationSpec

#: ``tasks.registry.TASK_GROUP``, spelled out: registering the ids at ``import habitbench``
#: reads the task names only, without importing the decision layer behind the registry
TASK_GROUP = "habitbench.tasks"
NAMESPACE = "habitbench"
ENV_ID = f"{NAMESPACE}/ConveyorPush-v0"
ENTRY_POINT = "habitbench.loop.gym_env:make_env"
_SCALARS = (bool, int, float, str, np.integer, np.floating, np.bool_)


def _has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


RENDER_MODES = ["rgb_array", "human"] if _has_display() else ["rgb_array"]
#: matplotlib backends that draw into files or buffers only, never a window
_FILE_BACKENDS = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def _check_window() -> None:
    """Refuse ``human`` rendering, with what to do, where no window can open."""
    if not _has_display():
        raise RuntimeError(
            "render_mode='human' needs a display (DISPLAY is not set); use "
            "render_mode='rgb_array' here, or run under xvfb-run"
        )
    import matplotlib
    import matplotlib.pyplot  # noqa: F401  (resolves the automatic backend)

    backend = matplotlib.get_backend().lower()
    if backend in _FILE_BACKENDS:
        raise RuntimeError(
            f"render_mode='human' needs an interactive matplotlib backend, "
            f"got {backend!r} (install Debian's python3-tk for TkAgg, or set "
            "MPLBACKEND); render_mode='rgb_array' works without one"
        )


def make_env(**kwargs: Any) -> TaskEnv:
    """What ``gymnasium.make`` calls: :class:`TaskEnv` itself, given the ``render_mode``
    as asked. Why not the class: ``gymnasium.make`` reads a creator's ``metadata``, and when
    ``human`` is not among its modes (headless, see :attr:`TaskEnv.metadata`) it swaps the
    mode for ``rgb_array`` and wraps the env in its HumanRendering window, which fails with
    "pygame is not installed" instead of this project's refusal (:func:`_check_window`)."""
    return TaskEnv(**kwargs)


def env_id(task: str) -> str:
    """The Gymnasium id of a registered task: ``habitbench/<task>-v0``."""
    return f"{NAMESPACE}/{task}-v0"


def observation_space(spec: ObservationSpec) -> spaces.Space:
    """The Gymnasium space of an :class:`ObservationSpec` (every element in ``[0, high]``)."""
    shape = tuple(int(n) for n in spec.shape)
    if not shape or min(shape) < 1:
        raise ValueError(f"an observation needs a non-empty shape, got {spec.shape!r}")
    if not 0 <= spec.high <= np.iinfo(np.uint8).max:
        raise ValueError(f"observation elements must fit a uint8, got high={spec.high!r}")
    if spec.high == 1:
        return spaces.MultiBinary(shape[0] if len(shape) == 1 else shape)
    return spaces.MultiDiscrete(np.full(shape, spec.high + 1), dtype=np.uint8)


class TaskEnv(gym.Env):
    """A registered task behind the Gymnasium interface.

    Args:
        task: a registered task name (``habitbench.tasks`` entry point).
        backend: ``reference`` or a backend registered for the task (``bullet``).
        case: one of the task's cases (default: its first).
        max_decisions: decisions after which the episode is truncated.
        decision_time_s: sim time charged before every action.
        **task_settings: fields of the task's config (e.g. ``belt_speed=13.2``), as values or
            as text (``--set task.X`` without the prefix).
    """

    #: ``render_modes``: ``human`` only where a display exists (so that Gymnasium's
    #: ``check_env``, which tries every declared mode, passes headless too);
    #: ``render_fps``: about one decision per frame at the conveyor's short action (0.1 s)
    metadata = {"render_modes": RENDER_MODES, "render_fps": 10}

    def __init__(
        self,
        task: str = "conveyor",
        backend: str = "reference",
        case: str | None = None,
        max_decisions: int = 2500,
        decision_time_s: float = 0.0,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 320),
        **task_settings: Any,
    ) -> None:
        from habitbench.loop.episode import Episode
        from tasks.registry import get_task

        if render_mode is not None and render_mode not in ("rgb_array", "human"):
            raise ValueError(
                f"unknown render_mode {render_mode!r}; choose rgb_array, human or None"
            )
        pybullet_window = render_mode == "human" and backend != "reference"
        if render_mode == "human" and not pybullet_window:
            _check_window()
        elif pybullet_window and not _has_display():
            raise RuntimeError(
                "render_mode='human' opens PyBullet's window, which needs a "
                "display (DISPLAY is not set); use render_mode='rgb_array' "
                "here, or run under xvfb-run"
            )
        self._pybullet_window = pybullet_window
        self.render_mode = render_mode
        self._render_size = (int(render_size[0]), int(render_size[1]))
        self._renderer: Any = None
        self._window: Any = None
        self._last_action: int | None = None

        if (
            isinstance(max_decisions, bool)
            or not int(max_decisions) == max_decisions
            or max_decisions < 1
        ):
            raise ValueError(f"max_decisions must be a positive integer, got {max_decisions!r}")
        if not decision_time_s >= 0.0:
            raise ValueError(f"decision_time_s must be >= 0, got {decision_time_s!r}")
        case = next(iter(get_task(task).cases)) if case is None else case
        self.episode = Episode(
            task,
            backend,
            case,
            task_settings,
            seed=0,
            decisions=int(max_decisions),
            images=False,
            backend_options={"gui": True} if pybullet_window else None,
        )
        self.task = self.episode.task
        self.perception = self.episode.perception
        self.max_decisions = int(max_decisions)
        self.decision_time_s = float(decision_time_s)
        self.action_space = spaces.Discrete(len(self.episode.actions))
        spec = self.episode.plugin.observation(self.episode.config)
        self.observation_space = observation_space(spec)
        self._shape = self.observation_space.shape
        self._terminal = False

    def _observation(self) -> np.ndarray:
        state = np.asarray(self.perception.state_array())
        return state.reshape(self._shape).astype(self.observation_space.dtype)

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        if (
            options.pop("next_trial", False)
            and self._terminal
            and not self.episode.finished
            and seed is None
        ):
            self.episode.next_trial()
        else:
            self.episode.seed = int(seed if seed is not None else self.np_random.integers(2**31))
            self.episode.begin()
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; known: next_trial")
        self._terminal = False
        self._last_action = None
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return self._observation(), {"sim_time_s": self.task.sim_time_ns * 1e-9}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        step = self.episode.step(int(action), self.decision_time_s)
        result = step.result
        info = {
            "sim_time_s": result.end_ns * 1e-9,
            "perceptions": result.perceptions,
            "perceived": result.perceived,
            **{k: v for k, v in result.info.items() if isinstance(v, _SCALARS)},
            **self.task.stats(),
        }
        terminated = bool(result.terminal or self.episode.finished)
        self._terminal = terminated
        truncated = self.episode.index >= self.max_decisions
        self._last_action = int(action)
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(result.reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The frame now (``rgb_array``), or draw it in the window (``human``); None without a
        render mode (Gymnasium warns)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; give one to "
                "gymnasium.make(..., render_mode='rgb_array')"
            )
            return None
        if self._pybullet_window:  # the world draws itself; pace it for the eye
            import time

            time.sleep(1.0 / self.metadata["render_fps"])
            return None
        if self._renderer is None:
            from habitbench.loop.render import Renderer

            self._renderer = Renderer(self.task, self._render_size)
        frame = self._renderer.frame(self._last_action)
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._window is None:
            plt.ion()
            fig, ax = plt.subplots(num="habitbench")
            ax.set_axis_off()
            self._window = (fig, ax.imshow(frame))
        else:
            self._window[1].set_data(frame)
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
        self.episode.close()


def register_envs() -> list[str]:
    """Register ``habitbench/ConveyorPush-v0`` and ``habitbench/<task>-v0`` for every task
    registered now (entry points scanned afresh, so a package installed since is found);
    idempotent. Returns the ids registered by this call."""
    wanted = {ENV_ID: "conveyor"}
    wanted.update({env_id(ep.name): ep.name for ep in entry_points(group=TASK_GROUP)})
    added = []
    for gym_id, task in wanted.items():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=ENTRY_POINT, kwargs={"task": task})
            added.append(gym_id)
    return added
