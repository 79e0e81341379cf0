"""Gymnasium environment ``habitbench/ConveyorPush-v0``: the conveyor task for any agent.

Actions: ``Discrete(3)`` (0 DN, 1 LC, 2 PA). Observation: the Perception Module's two
8-element memories (``M_bs`` then ``M_bt``, element 0 newest) as ``MultiBinary(16)``. The task
is continuing; an episode is truncated after ``max_decisions`` decisions. ``info`` holds the
sim time, the step's perceptions and what the backend adds (belt speed, counters).

Each decision may cost sim time (``decision_time_s``, charged before the action, as in the
runner): an agent that thinks longer sees the belt move on.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from tasks.conveyor import ConveyorConfig, ReferenceConveyor
from tasks.perception import MemoryStates

ENV_ID = "habitbench/ConveyorPush-v0"


class ConveyorPushEnv(gym.Env):
    """The paper's conveyor task behind the Gymnasium interface.

    Args:
        backend: ``reference`` (exact numpy belt) or ``bullet`` (the PyBullet world).
        max_decisions: decisions per episode (truncation).
        decision_time_s: sim time charged before every action.
        **task_params: :class:`ConveyorConfig` fields (e.g. ``belt_speed=13.2``).
    """

    metadata = {"render_modes": []}

    def __init__(self, backend: str = "reference", max_decisions: int = 2500,
                 decision_time_s: float = 0.0, **task_params: Any) -> None:
        cfg = ConveyorConfig(**task_params)
        if backend == "reference":
            self.task = ReferenceConveyor(cfg)
        elif backend == "bullet":
            from bullet_sim.conveyor_world import BulletConveyor

            self.task = BulletConveyor(cfg)
        else:
            raise ValueError(f"unknown backend {backend!r}; choose reference or bullet")
        self.perception = MemoryStates(self.task.modalities)
        self.max_decisions = max_decisions
        self.decision_time_s = decision_time_s
        self.action_space = spaces.Discrete(len(self.task.actions))
        self.observation_space = spaces.MultiBinary(2 * 8)
        self._decisions = 0

    def _observation(self) -> np.ndarray:
        return self.perception.state_array().reshape(-1).astype(np.int8)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.task.reset(seed)
        self.perception.reset(self.task.sim_time_ns)
        self._decisions = 0
        return self._observation(), {"sim_time_s": 0.0}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        result = self.task.step(int(action), self.decision_time_s)
        self.perception.observe(result)
        self._decisions += 1
        info = {
            "sim_time_s": result.end_ns * 1e-9,
            "perceptions": result.perceptions,
            "perceived": result.perceived,
            "belt_speed": result.info.get("belt_speed"),
            **self.task.stats(),
        }
        truncated = self._decisions >= self.max_decisions
        return self._observation(), float(result.reward), bool(result.terminal), truncated, info

    def close(self) -> None:
        self.task.close()


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="habitbench.gym_env:ConveyorPushEnv")
