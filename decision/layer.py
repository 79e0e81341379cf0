"""The Decision Layer: experts, a meta-controller, a state index, and the time they cost.

It is the one object every driver (headless runner, Gymnasium env, ROS decide node) uses:
``decide(state)`` then ``learn(state, action, reward, next_state)``. It guards every plugin
call: an exception, an invalid action, NaN values or a hung call become a
:class:`~decision.errors.PluginFault` that names the plugin and the fault.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np

from decision.base import OWN_DECISION, Decision, Expert, MetaController, Proposal
from decision.controller import Controller, flat_assignments
from decision.errors import NonFiniteReward, PluginFault
from decision.faults import Timeout, deadline
from decision.perception import StateIndex
from decision.softmax import SCALAR_BELOW, ordered_sum
from decision.timing import TimeModel

#: the role whose deliberation is "planning" (the flexible, model-based expert)
PLANNING_ROLE = "mb"

#: the most sim seconds one decision may be charged: the longest an action may last (the
#: tasks' bound, 60 s). The task steps its world through the latency (the belt moves while
#: the layer thinks), so a latency of 1e12 s would step ~10^13 blocks and never end; the
#: decision timeout bounds wall time, not this. Checked per decision, one comparison.
MAX_LATENCY_S = 60.0

#: what a plugin raises that is its fault: any exception, ``SystemExit`` included (a
#: plugin's ``sys.exit()`` would otherwise end the run silently, with exit status 0 and no
#: summary); not ``KeyboardInterrupt`` (the user's Ctrl-C, an interruption of the run)
PLUGIN_ERRORS = (Exception, SystemExit)


def planning_time(decision: Decision) -> float:
    """Sim seconds the planning role spent on a decision (0 when it was not consulted)."""
    return float(decision.info.get("consulted", {}).get(PLANNING_ROLE, 0.0))


#: the random stream of each role: fixed numbers for the built-in roles (those the layer
#: gave them before streams were keyed by role, but MF alone's), a number from the name for
#: any other role
ROLE_STREAMS = {"meta": 0, "mb": 1, "mf": 2}


def stream(seed: int, role: str) -> np.random.SeedSequence:
    """The random stream of ``role`` for a run's ``seed``: a child of the seed that depends
    on the seed and the role only, never on which other experts the controller has, so that
    every controller's MF draws what MF alone draws (common random numbers: runs of two
    controllers with one seed are paired)."""
    key = ROLE_STREAMS.get(role)
    if key is None:
        key = (1 << 32) + zlib.crc32(role.encode())
    return np.random.SeedSequence(seed, spawn_key=(key,))


#: no key looked up yet (a caller's key may be anything hashable, None too)
_NO_KEY = object()


class DecisionLayer:
    """Holds the experts and the meta-controller, and charges decision time."""

    def __init__(
        self,
        meta: MetaController,
        experts: Mapping[str, Expert],
        time_model: TimeModel,
        n_actions: int,
        timeout_s: float | None = None,
        labels: Mapping[str, str] | None = None,
    ) -> None:
        self.meta = meta
        self.experts = dict(experts)
        self.time_model = time_model
        #: the process clock is read around a proposal only when the charge uses it (two
        #: clock reads cost ~3 % of a habitual decision; under ``modelled`` nothing reads them)
        self._measuring = time_model.kind == "measured"
        self.n_actions = n_actions
        self.timeout_s = timeout_s
        self._guard = deadline(timeout_s)  # one guard for every decision (they never nest)
        self.states = StateIndex()
        self.labels = dict(labels or {})
        self._consulted: dict[str, Proposal] = {}
        #: each consulted role's charged latency this decision (the decision's ``consulted``)
        self._latencies: dict[str, float] = {}
        self._state = 0
        #: the keys whose ids the layer last looked up (the decided state's, the successor
        #: learned from): the loop hands each back once more (learn's state, the next
        #: decision's), and the same object needs no second lookup
        self._state_key: Hashable = _NO_KEY
        self._next_key: Hashable = _NO_KEY
        self._next_id = 0

    # -- construction -----------------------------------------------------------------
    @classmethod
    def build(
        cls,
        controller: str | Controller,
        n_actions: int,
        seed: int,
        params: Mapping[str, Mapping[str, Any]] | None = None,
        time_model: TimeModel | None = None,
        timeout_s: float | None = None,
    ) -> DecisionLayer:
        """Build from a resolved :class:`~decision.controller.Controller` (or a name and
        ``params``, resolved here): nothing is loaded or validated again.

        Args:
            controller: a resolved controller, or a meta-controller name (or ``module:attr``).
            n_actions: size of the action set.
            seed: master seed; every component gets its own independent stream.
            params: with a name only: ``{"meta": {...}, "<role>": {...}, "roles": {role:
                expert}}``.
            time_model: how decisions are charged (default: modelled).
            timeout_s: wall-clock limit of one decision (None: no limit).
        """
        if isinstance(controller, str):
            controller = Controller.resolve(controller, flat_assignments(params or {}))
        elif params:
            raise TypeError("params are given with a controller's name, not a resolved one")
        time_model = time_model or TimeModel()
        experts: dict[str, Expert] = {}
        labels = {}
        for role, r in controller.roles.items():
            rng = np.random.default_rng(stream(seed, role))
            experts[role] = r.cls(n_actions, r.params, rng, time_model)
            labels[role] = f"expert {role!r} ({r.expert})"
        meta = controller.meta_cls(
            experts, controller.meta_params, np.random.default_rng(stream(seed, "meta")), n_actions
        )
        labels["meta"] = f"meta-controller {controller.name!r}"
        return cls(meta, experts, time_model, n_actions, timeout_s, labels)

    # -- the loop ---------------------------------------------------------------------
    def state_id(self, key: Hashable) -> int:
        return self.states.id(key)

    def decide(self, state_key: Hashable, signals: Mapping[str, float] | None = None) -> Decision:
        """Let the meta-controller choose, consulting experts; returns the charged decision.

        ``signals`` are optional task-level observations beyond the state (e.g. the belt
        tracker's innovation), offered to the meta-controller as ``meta.signals``.
        """
        s = self._next_id if state_key is self._next_key else self.states.id(state_key)
        self._state, self._state_key = s, state_key
        self.meta.signals = signals or {}
        self._consulted, self._latencies = {}, {}
        try:
            with self._guard:
                decision = self.meta.decide(s, self._consult)
        except PluginFault:
            raise
        except Timeout:
            who = self._current or "meta"
            raise PluginFault(
                f"{self.labels.get(who, who)} exceeded the decision timeout of {self.timeout_s} s"
            ) from None
        except PLUGIN_ERRORS as exc:  # a plugin's own bug: name it, keep the message
            raise PluginFault(
                f"{self.labels.get('meta', 'meta-controller')} raised {type(exc).__name__}: {exc}"
            ) from exc
        self._check_decision(decision)
        decision.info["consulted"] = self._latencies
        return decision

    _current: str | None = None

    def _consult(self, role: str) -> Proposal:
        cached = self._consulted.get(role)
        if cached is not None:
            return cached
        expert = self.experts.get(role)
        if expert is None:
            raise PluginFault(f"{self.labels.get('meta')} consulted unknown role {role!r}")
        self._current = role
        t0 = self.time_model.now_ns() if self._measuring else 0
        try:
            proposal = expert.propose(self._state, len(self.states))
        except (PluginFault, Timeout):
            raise
        except PLUGIN_ERRORS as exc:
            raise PluginFault(
                f"{self.labels.get(role, role)} raised {type(exc).__name__}: {exc}"
            ) from exc
        measured = self.time_model.now_ns() - t0 if self._measuring else 0
        self._current = None
        self._check_proposal(role, proposal)
        proposal.measured_ns = measured
        latency = proposal.latency_s = self.time_model.charge(proposal.modelled_s, measured)
        self._consulted[role] = proposal
        self._latencies[role] = latency
        return proposal

    def learn(
        self,
        state_key: Hashable,
        action: int,
        reward: float,
        next_key: Hashable,
        terminal: bool = False,
        decision: Decision | None = None,
        source: str = "the caller",
    ) -> None:
        """Every expert learns from the executed transition, whoever chose the action.

        A reward that is not a finite number is refused (:class:`NonFiniteReward`, naming
        ``source``) before any expert sees it: nothing is learned from the transition.
        """
        check_reward(reward, source)
        s = self._state if state_key is self._state_key else self.states.id(state_key)
        s2 = self.states.id(next_key)
        self._next_key, self._next_id = next_key, s2
        for role, expert in self.experts.items():
            try:
                expert.learn(s, action, reward, s2, terminal)
            except PLUGIN_ERRORS as exc:
                raise PluginFault(
                    f"{self.labels.get(role, role)} raised {type(exc).__name__} while "
                    f"learning: {exc}"
                ) from exc
        if decision is not None:
            try:
                self.meta.learn(s, action, reward, s2, terminal, decision)
            except PLUGIN_ERRORS as exc:
                raise PluginFault(
                    f"{self.labels.get('meta')} raised {type(exc).__name__} while learning: {exc}"
                ) from exc

    def end_trial(self) -> None:
        for role, expert in self.experts.items():
            try:
                expert.end_trial()
            except PLUGIN_ERRORS as exc:
                raise PluginFault(
                    f"{self.labels.get(role, role)} raised {type(exc).__name__} ending a "
                    f"trial: {exc}"
                ) from exc

    # -- validation -------------------------------------------------------------------
    def _fault(self, who: str, what: str) -> PluginFault:
        """The fault ``what`` of the plugin in role ``who`` (or ``meta``), named by its label
        (looked up only for a fault: the checks below run every decision)."""
        default = "meta-controller" if who == "meta" else who
        return PluginFault(f"{self.labels.get(who, default)} {what}")

    def _check_proposal(self, role: str, p: Proposal) -> None:
        if not isinstance(p, Proposal):
            raise self._fault(role, f"returned {type(p).__name__}, not a Proposal")
        a, n = p.action, self.n_actions
        if not _valid_action(a, n):
            raise self._fault(role, f"proposed invalid action {a!r}")
        if not _all_finite(p.given_values):
            raise self._fault(role, f"returned non-finite action values {p.given_values!r}")
        cost = p.modelled_s
        if not (_is_number(cost) and 0 <= cost <= MAX_LATENCY_S):  # (a NaN fails it)
            raise self._fault(
                role,
                f"reported an invalid cost {cost!r} (sim seconds, 0 to {MAX_LATENCY_S:g})",
            )

    def _check_decision(self, d: Decision) -> None:
        if not isinstance(d, Decision):
            raise self._fault("meta", f"returned {type(d).__name__}, not a Decision")
        a, n = d.action, self.n_actions
        if not _valid_action(a, n):
            raise self._fault("meta", f"chose invalid action {a!r}")
        if d.expert not in self.experts and d.expert != OWN_DECISION:
            raise self._fault(
                "meta",
                f"named expert {d.expert!r}, which the layer does not have "
                f"(roles: {', '.join(sorted(self.experts))}, or {OWN_DECISION!r} for its own)",
            )
        latency = d.latency_s
        if not (_is_number(latency) and 0 <= latency <= MAX_LATENCY_S):
            # one comparison bounds it, NaN included: the charged time is stepped through
            raise self._fault(
                "meta",
                f"returned an invalid latency {latency!r} (sim seconds, 0 to "
                f"{MAX_LATENCY_S:g}: no decision may last longer than the longest action)",
            )
        probs = d.given_probs
        if probs is not None and not _is_distribution(probs, n):
            raise self._fault(
                "meta",
                f"returned invalid probabilities {probs!r} (one per action, >= 0, summing to 1)",
            )


def check_reward(reward: object, source: str, decision: int | None = None) -> float:
    """``reward`` as a float, or :class:`NonFiniteReward` naming ``source`` (and the
    ``decision`` it came at, if given: the name is made only for a fault) when it is not a
    finite number (NaN, ±inf, or not a number at all)."""
    if type(reward) is float and math.isfinite(reward):  # (every decision: the common case)
        return reward
    if decision is not None:
        source = f"{source} at decision {decision}"
    try:
        value = float(reward)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise NonFiniteReward(
            f"reward {reward!r} from {source} is not a number; nothing learned from it"
        ) from None
    if not math.isfinite(value):
        raise NonFiniteReward(
            f"reward {reward!r} from {source} is not a finite number; nothing learned from it"
        )
    return value


def _is_number(x: object) -> bool:
    """An int or a float (what a cost or a latency may be; a float first: the common case)."""
    return type(x) is float or isinstance(x, int | float)


def _all_finite(values: Any) -> bool:
    """Every element of ``values`` is a finite number (a list's, as the built-in experts give
    them, or a float array's few elements as Python floats: numpy's reduction costs more
    than the check on an action's values)."""
    if type(values) is list:
        try:
            return all(map(math.isfinite, values))
        except TypeError:  # not a number
            return False
    if isinstance(values, np.ndarray) and values.dtype.kind == "f" and values.size < SCALAR_BELOW:
        floats = values.tolist() if values.ndim == 1 else values.ravel().tolist()
        return all(map(math.isfinite, floats))
    return bool(np.isfinite(values).all())  # (np.all's dispatch costs twice the check)


def _is_distribution(probs: object, n: int) -> bool:
    """``probs`` is an array (or a list, as the built-in experts give them) of ``n``
    probabilities: each >= 0, summing to 1 (to 1e-6). NaN fails both comparisons; ±inf fails
    the sum's."""
    if type(probs) is list:
        try:
            return len(probs) == n and min(probs) >= 0 and abs(ordered_sum(probs) - 1.0) <= 1e-6
        except (TypeError, ValueError):  # not numbers, or none
            return False
    if not (isinstance(probs, np.ndarray) and probs.shape == (n,)):
        return False
    if probs.dtype.kind == "f" and n < SCALAR_BELOW:
        p = probs.tolist()
        return min(p) >= 0 and abs(ordered_sum(p) - 1.0) <= 1e-6
    return bool(probs.min() >= 0 and abs(probs.sum() - 1.0) <= 1e-6)


def _valid_action(a: object, n: int) -> bool:
    if type(a) is int:  # what the built-in plugins return; a bool's type is bool
        return 0 <= a < n
    return isinstance(a, int | np.integer) and not isinstance(a, bool) and 0 <= int(a) < n
