"""The plugin contract: experts propose actions, a meta-controller decides who controls.

Experts and meta-controllers see only dense state ids (ints from 0), action ids, rewards and
time costs. They never see the simulator. To add one, subclass :class:`Expert` or
:class:`MetaController`, give it a ``Params`` dataclass (see :func:`param`), and register it
by entry point (groups ``habitbench.experts`` and ``habitbench.meta_controllers``).
``decision/meta/fixed.py`` is the smallest example to copy.
"""

from __future__ import annotations

import dataclasses
import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from decision.errors import ParameterError
from decision.softmax import Uniforms
from decision.timing import TimeModel


def param(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple | None = None,
    doc: str = "",
) -> Any:
    """A documented, range-checked plugin parameter (a dataclass field)."""
    meta = {
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "choices": choices,
        "doc": doc,
    }
    return field(default=default, metadata=meta)


#: the largest magnitude of any real-valued parameter a plugin or a task is given (a
#: reward, a cost, an initial value, a variance, a rate): a run multiplies such values by
#: counts of up to 10^7 decisions and 10^4 blocks a decision, and squares them (variances,
#: least-squares slopes), so 10^6 keeps every sum of a run below ~10^40, far from the
#: float's 1.8e308, where 1e300 overflows to Infinity and NaN within a few decisions
MAX_MAGNITUDE = 1e6

#: what a number given as text may look like: digits, one point, an exponent; no
#: underscores (``float("0_1")`` is 1.0), no spaces inside, no ``nan``/``inf``, no hex
_FLOAT_TEXT = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_INT_TEXT = re.compile(r"[+-]?\d+", re.ASCII)


def parse_number(name: str, text: str, typ: type = float) -> Any:
    """``text`` as an int or a float, strictly: the one parser of numbers given as text.

    Python's own ``float``/``int`` accept ``"0_1"`` (as 1), ``"1_0e-1"`` (1.0), ``" 1"`` and
    non-ASCII digits; this accepts only plain decimal spellings, finite, and refuses the rest
    with a :class:`ParameterError` naming ``name``.
    """
    pattern = _INT_TEXT if typ is int else _FLOAT_TEXT
    if typ is float and text.lstrip("+-").lower() in ("nan", "inf", "infinity"):
        raise ParameterError(f"{name} must be a finite number, got {text!r}")
    if not pattern.fullmatch(text):
        raise ParameterError(
            f"{name} must be a {typ.__name__}, got {text!r} (plain decimal digits"
            + (")" if typ is int else ", like 0.1 or 1e-3)")
        )
    out = typ(text)
    if typ is float and not math.isfinite(out):
        raise ParameterError(f"{name} must be a finite number, got {text!r}")
    return out


def check_magnitude(name: str, value: float) -> float:
    """``value`` if ``|value| <= MAX_MAGNITUDE``, else a ParameterError naming ``name``."""
    if not -MAX_MAGNITUDE <= value <= MAX_MAGNITUDE:
        raise ParameterError(
            f"{name} must be at most {MAX_MAGNITUDE:g} in magnitude (a run's sums and "
            f"squares of it must stay finite), got {value!r}"
        )
    return value


@dataclass(frozen=True)
class NoParams:
    """For plugins without parameters."""


def coerce_value(name: str, value: Any, typ: type) -> Any:
    """``value`` (text from the command line, or a number) as ``typ``; booleans only from
    true/false/yes/no/on/off/1/0, so a typo is refused rather than read as False; numbers
    strictly (:func:`parse_number`), and a float at most :data:`MAX_MAGNITUDE` in size."""
    if isinstance(value, str):
        text = value.strip()
        if typ is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ParameterError(f"{name} must be true or false, got {value!r}")
        if typ is float or typ is int:
            out = parse_number(name, text, typ)
            return check_magnitude(name, out) if typ is float else out
        try:
            return typ(text)
        except ValueError:
            raise ParameterError(f"{name} must be a {typ.__name__}, got {value!r}") from None
    if typ is float and isinstance(value, int | float) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ParameterError(f"{name} must be a finite number, got {value!r}")
        return check_magnitude(name, float(value))
    if typ is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, typ):
        return value
    raise ParameterError(f"{name} must be a {typ.__name__}, got {value!r}")


def build_params(params_cls: type, values: Mapping[str, Any], owner: str) -> Any:
    """Validate ``values`` against ``params_cls`` fields: names, types, ranges, choices."""
    known = {f.name: f for f in dataclasses.fields(params_cls)}
    unknown = set(values) - set(known)
    if unknown:
        raise ParameterError(
            f"{owner} has no parameter {sorted(unknown)[0]!r}; known: {', '.join(known) or 'none'}"
        )
    kwargs = {}
    hints = {f.name: type(f.default) for f in known.values()}
    for name, value in values.items():
        kwargs[name] = coerce_value(f"{owner}.{name}", value, hints[name])
    obj = params_cls(**kwargs)
    for f in known.values():
        v = getattr(obj, f.name)
        m = f.metadata
        label = f"{owner}.{f.name}"
        if m.get("choices") and v not in m["choices"]:
            raise ParameterError(f"{label} must be one of {m['choices']}, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise ParameterError(f"{label} must be finite, got {v!r}")
        lo, hi = m.get("lo"), m.get("hi")
        if lo is not None and (v < lo or (m.get("lo_open") and v == lo)):
            raise ParameterError(f"{label}={v} is out of range {_range_text(m)}")
        if hi is not None and (v > hi or (m.get("hi_open") and v == hi)):
            raise ParameterError(f"{label}={v} is out of range {_range_text(m)}")
    return obj


def _range_text(m: Mapping[str, Any]) -> str:
    lo = "-inf" if m["lo"] is None else m["lo"]
    hi = "inf" if m["hi"] is None else m["hi"]
    return f"{'(' if m['lo_open'] else '['}{lo}, {hi}{')' if m['hi_open'] else ']'}"


def describe_params(params_cls: type) -> list[tuple[str, Any, str, str]]:
    """``(name, default, range, doc)`` of every parameter, for ``--help`` and the README."""
    out = []
    for f in dataclasses.fields(params_cls):
        m = f.metadata
        rng = ""
        if m.get("choices"):
            rng = "|".join(map(str, m["choices"]))
        elif m.get("lo") is not None or m.get("hi") is not None:
            rng = _range_text(m)
        out.append((f.name, f.default, rng, m.get("doc", "")))
    return out


class _ReadAsArray:
    """A field of numbers read as an array (see :class:`Proposal`): what was given is kept in
    the slot ``given_<name>`` (what the decision layer checks), and a list given is made an
    array, once, when the field is first read; None stays None."""

    __slots__ = ("slot",)

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = f"given_{name}"

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        given = getattr(obj, self.slot)
        if given is None or isinstance(given, np.ndarray):
            return given
        array = np.array(given)
        setattr(obj, self.slot, array)
        return array

    def __set__(self, obj: Any, value: Any) -> None:
        setattr(obj, self.slot, value)


class Proposal:
    """An expert's answer for one state.

    ``values`` and ``probs`` may be given as arrays or as lists of floats; they read as
    arrays, a list made one on first use. Why: the built-in experts compute a few actions'
    numbers as Python floats, and two arrays made for every proposal and read back as floats
    by the decision layer's checks cost 7 % of a habitual run, where nothing else reads them.

    Attributes:
        action: the action the expert would take (sampled by its own softmax).
        values: its action values for the state (length = number of actions).
        probs: its action probabilities (the softmax it sampled from).
        modelled_s: the modelled cost of producing this proposal, in seconds.
        measured_ns: process time the call took (filled in by the decision layer under the
            ``measured`` time model; 0 under the others, which never read the clock).
        latency_s: sim seconds charged under the run's time model (filled in by the layer).
        info: counted work and diagnostics (e.g. ``backups``, ``sweeps``, ``focus``).
    """

    __slots__ = (
        "action",
        "given_values",
        "given_probs",
        "modelled_s",
        "measured_ns",
        "latency_s",
        "info",
    )

    def __init__(
        self,
        action: int,
        values: np.ndarray | list[float],
        probs: np.ndarray | list[float],
        modelled_s: float,
        measured_ns: int = 0,
        latency_s: float = 0.0,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.action = action
        #: ``values`` and ``probs`` as given (what the layer checks; an array once read)
        self.given_values = values
        self.given_probs = probs
        self.modelled_s = modelled_s
        self.measured_ns = measured_ns
        self.latency_s = latency_s
        self.info = {} if info is None else info

    values = _ReadAsArray()
    probs = _ReadAsArray()

    def __repr__(self) -> str:
        return (
            f"Proposal(action={self.action!r}, values={self.given_values!r}, "
            f"probs={self.given_probs!r}, modelled_s={self.modelled_s!r}, "
            f"measured_ns={self.measured_ns!r}, latency_s={self.latency_s!r}, info={self.info!r})"
        )


class Expert(ABC):
    """A learner that proposes actions. Subclass, then register by entry point.

    Contract:
        * ``propose(state, n_states)`` is called at most once per decision, only when the
          meta-controller consults this expert. ``n_states`` is the number of states known
          to the decision layer (ids ``0 .. n_states-1``; ids only grow).
        * ``learn`` is called after *every* executed transition, whoever chose the action.
        * the expert draws random numbers only from ``self.rng``.
    """

    #: name under which the expert is registered
    name: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams

    def __init__(
        self, n_actions: int, params: Any, rng: np.random.Generator, time_model: TimeModel
    ) -> None:
        self.n_actions = n_actions
        self.params = params
        self.rng = rng
        #: ``rng``'s uniform variates a block at a time, for a plugin whose every draw is
        #: one of them (the built-in experts' softmax): :class:`decision.softmax.Uniforms`
        self.uniforms = Uniforms(rng)
        self.time_model = time_model

    @abstractmethod
    def propose(self, state: int, n_states: int) -> Proposal:
        """Values, probabilities and a sampled action for ``state``, with their cost."""

    @abstractmethod
    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        """Learn from one experienced transition."""

    def uncertainty(self, state: int) -> np.ndarray | None:
        """Variance of each action value in ``state``, if the expert has one."""
        return None

    def end_trial(self) -> None:  # noqa: B027 - optional hook
        """Called when a trial-based task ends a trial (e.g. to reset eligibility)."""


#: the expert name of a decision the meta-controller takes on its own, consulting no expert
#: (the negative controls of :mod:`decision.meta.oracle`)
OWN_DECISION = "meta"


class Decision:
    """What the meta-controller decided: the action, who chose it, and its latency.

    ``probs`` (None: not given) may be an array or a list of floats, and reads as an array,
    as a :class:`Proposal`'s (a decision that follows an expert takes its probabilities as
    the expert gave them)."""

    __slots__ = ("action", "expert", "latency_s", "given_probs", "info")

    def __init__(
        self,
        action: int,
        expert: str,
        latency_s: float,
        probs: np.ndarray | list[float] | None = None,
        info: dict[str, Any] | None = None,
    ) -> None:
        self.action = action
        self.expert = expert
        self.latency_s = latency_s
        self.given_probs = probs
        self.info = {} if info is None else info

    probs = _ReadAsArray()

    def __repr__(self) -> str:
        return (
            f"Decision(action={self.action!r}, expert={self.expert!r}, "
            f"latency_s={self.latency_s!r}, probs={self.given_probs!r}, info={self.info!r})"
        )


#: ``consult(role)`` runs the expert of that role on the current state (once per decision).
Consult = Callable[[str], Proposal]


class MetaController(ABC):
    """Arbitrates between experts. Subclass, then register by entry point.

    ``roles`` maps the role names the criterion uses (e.g. ``"mf"``, ``"mb"``) to the expert
    plugins that fill them by default; users may swap an expert with ``--set roles.mf=NAME``.
    ``decide`` consults the experts it needs through ``consult`` (the layer measures and
    charges each call) and returns a :class:`Decision`. Its latency is the time the criterion
    really waits for: the chosen expert's when experts run in parallel.
    """

    name: ClassVar[str] = ""
    Params: ClassVar[type] = NoParams
    roles: ClassVar[dict[str, str]] = {"mf": "mf", "mb": "mb"}
    #: task-level signals of the last step (e.g. ``belt_innovation``), set before ``decide``
    signals: Mapping[str, float] = {}

    def __init__(
        self, experts: Mapping[str, Expert], params: Any, rng: np.random.Generator, n_actions: int
    ) -> None:
        self.experts = dict(experts)
        self.params = params
        self.rng = rng
        self.uniforms = Uniforms(rng)  # (as an expert's)
        self.n_actions = n_actions

    @abstractmethod
    def decide(self, state: int, consult: Consult) -> Decision:
        """Choose the action for ``state``."""

    def learn(  # noqa: B027 - an optional hook, not abstract
        self,
        state: int,
        action: int,
        reward: float,
        next_state: int,
        terminal: bool,
        decision: Decision,
    ) -> None:
        """Optional: learn from the executed transition (e.g. a gating network)."""

    @staticmethod
    def follow(role: str, proposal: Proposal) -> Decision:
        """The decision of letting ``role`` act: its action, its probabilities, its latency."""
        return Decision(proposal.action, role, proposal.latency_s, proposal.given_probs)
