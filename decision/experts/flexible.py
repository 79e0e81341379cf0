"""The Flexible Expert (MB): learned reward and transition models, bounded focused planning.

Model (nothing given a priori):

* ``R(s, a)`` = the last reward obtained for (s, a).
* Eq. (5): ``T(s,a,s') += α_MB·(1 − T(s,a,s'))`` for the observed successor; the other
  successors of (s, a) decay by ``(1 − α_MB)``, so T(s, a, ·) stays a distribution.

Planning (value iteration from the current Q table, Jacobi sweeps on arrays), Eq. (6) as
printed by default::

    Q(s,a) = max( R(s,a), γ·Σ_s' T(s,a,s')·max_a' Q(s',a') )

or the standard backup ``R + γ·Σ T·max Q`` (``backup=standard``). Sweeps stop at
convergence (``max |ΔQ| < tolerance``) or when the next sweep would exceed the planning
budget (sim seconds under the run's time model): the approximate Q values are then used.

Focused planning, Eqs. (7)-(10): only the N most visited states (plus the current state,
whose values the decision needs) are swept, with N from the entropy of the visit counts.
The successors' values outside the focus are read, not updated.

The transition model is stored as edge arrays (source state-action, successor, probability),
and a sweep is a ``bincount`` over the focused edges: no dicts of dicts in the hot loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from decision.base import Expert, Proposal, param
from decision.softmax import choose_floats
from decision.table import GrowingTable
from decision.timing import (
    MB_BACKUP_S,
    MB_DECISION_S,
    MB_EDGE_S,
    MB_FOCUS_PER_STATE_S,
    MB_SWEEP_S,
    TimeModel,
)


@dataclass(frozen=True)
class FlexibleParams:
    alpha: float = param(0.5, 0.0, 1.0, lo_open=True, doc="transition learning rate α_MB")
    gamma: float = param(0.5, 0.0, 1.0, hi_open=True, doc="discount γ_MB")
    tau: float = param(0.1, 0.0, None, lo_open=True, doc="softmax temperature τ_MB")
    backup: str = param(
        "printed",
        choices=("printed", "standard"),
        doc="Eq. (6) as printed (max of R and future) or R + γ·future",
    )
    budget_s: float = param(
        0.01, 0.0, None, lo_open=True, doc="planning budget per decision, sim seconds"
    )
    focus: bool = param(True, doc="focused planning on the N most visited states, Eqs. (7)-(10)")
    sigma: float = param(0.05, 0.0, None, doc="σ of ω = 1/(1+exp(−σ·|S|)), Eq. (9)")
    tolerance: float = param(1e-4, 0.0, None, lo_open=True, doc="convergence: max |ΔQ|")
    max_sweeps: int = param(200, 1, None, doc="hard cap on sweeps per decision")
    warm_start: bool = param(True, doc="start planning from the previous Q (else from 0)")
    initial_value: float = param(0.0, doc="initial Q of new states")
    cost_scale: float = param(
        1.0,
        0.0,
        None,
        lo_open=True,
        doc="multiplies the modelled cost of MB's work (a slower machine "
        "or implementation); the budget still bounds it",
    )


#: the reductions ``ndarray.sum`` and ``ndarray.max`` call, without their Python wrappers
#: (a microsecond each, several times a decision): the very same results
_sum, _max = np.add.reduce, np.maximum.reduce

#: up to this many actions a sweep's state values (each row's maximum) are the columns'
#: running maximum, ``max(max(q0, q1), q2)``: the order numpy's row reduction takes for so
#: few, so the very same bits, signed zeros and NaNs included (``tests/test_equations.py``);
#: from 5 on numpy's reduction takes another order and is called itself
ROW_MAX_COLUMNS = 4


class RowMax:
    """``np.maximum.reduce(q, axis=1)`` of a table whose values change in place, sweep after
    sweep: numpy reduces a (states × 3) table row by row, with a call of its inner loop for
    every state (3 µs for 50 states, 17 for 400); two elementwise maximums of its columns,
    into one buffer, give the same numbers in a microsecond."""

    __slots__ = ("table", "columns", "out")

    def __init__(self, table: np.ndarray) -> None:
        self.table = table
        n_states, n_actions = table.shape
        few = 1 < n_actions <= ROW_MAX_COLUMNS
        self.columns = [table[:, a] for a in range(n_actions)] if few else []
        self.out = np.empty(n_states, dtype=table.dtype) if few else None

    def __call__(self) -> np.ndarray:
        """Each row's maximum now (a buffer that the next call overwrites)."""
        out = self.out
        if out is None:
            return _max(self.table, axis=1)
        columns = self.columns
        np.maximum(columns[0], columns[1], out=out)
        for column in columns[2:]:
            np.maximum(out, column, out=out)
        return out


def visit_entropy(visits: np.ndarray) -> float:
    """Eq. (7): Shannon entropy, in bits, of the visit distribution."""
    total = _sum(visits)
    if total <= 0:
        return 0.0
    p = visits[visits > 0] / total
    return float(-_sum(p * np.log2(p)))


def focus_size(visits: np.ndarray, sigma: float) -> int:
    """Eqs. (7)-(10): N = R_n·|S| with R_n = (1 − ω) + ω·H/H_max, ω = 1/(1+e^{−σ|S|}).

    ``visits`` holds the counts of the |S| known states. With a single known state
    (H_max = 0) the ratio R_c is taken as 1. N is rounded up, and at least 1.
    """
    return _focus_size(len(visits), lambda: visit_entropy(visits), sigma)


def _focus_size(n: int, entropy: Callable[[], float], sigma: float) -> int:
    """:func:`focus_size` of ``n`` states whose visits' entropy ``entropy()`` gives (asked
    only when it is needed)."""
    if n == 0:
        return 0
    return _rounded_up(n, _focus_unrounded(n, entropy, sigma))


def _focus_unrounded(n: int, entropy: Callable[[], float], sigma: float) -> float:
    """``R_n·n − 1e-9`` of ``n >= 1`` states, the N of :func:`focus_size` before it is
    rounded up: one function, so that every entropy given goes through the same float
    operations (each rounding monotone: a larger entropy never gives a smaller value)."""
    h_max = math.log2(n)
    r_c = entropy() / h_max if h_max > 0 else 1.0
    omega = 1.0 / (1.0 + math.exp(-sigma * n))
    r_n = (1.0 - omega) + omega * r_c
    return r_n * n - 1e-9


def _rounded_up(n: int, unrounded: float) -> int:
    """N from :func:`_focus_unrounded`: rounded up, at least 1 and at most ``n``."""
    return max(1, min(n, math.ceil(unrounded)))


#: how far the kept entropy's N before rounding (:meth:`VisitCounts.focus_size`) may lie
#: from numpy's entropy's. With ε = 2^-53, T visits (below 2^53), n known states, libm's
#: log2 within 1 ulp and numpy's within 4: the kept ``Σ c·log2 c`` drifts by at most
#: ``RESYNC``·ε·(S + 2·log2 T + 4) between exact re-summings and its terms are within 3 ulp,
#: so |H_kept − H| ≤ ε·(RESYNC + 8)·(log2 T + 4); numpy's |H_numpy − H| ≤ ε·(n + 12)·log2 n
#: (its n-term sum within n ulp of the terms' magnitudes). At 4096 states and 2^53 visits the
#: two differ by under 1.2e-11; N before rounding moves by at most n times as much (its
#: slope in H is ω·n/log2 n ≤ n), plus 5·n ulp of its own rounding each: under 5e-8, a
#: twentieth of the margin
FOCUS_MARGIN = 1e-6
#: above so many known states the bound above no longer stays under the margin: the focus
#: size comes from numpy's entropy every time
KEPT_ENTROPY_STATES = 4096


def _frozen(array: np.ndarray) -> np.ndarray:
    """``array``, read-only: a focus kept is the same states as long as it is the same array."""
    array.flags.writeable = False
    return array


class VisitCounts:
    """How often each known state was the state of a transition learned (Eq. 7's counts), and
    what the focus reads of them every decision, kept up to date visit by visit: their total,
    how many states have none, and the states ranked (most visits first, the lower id first
    among ties).

    Why kept: a plan's focus read them whole every decision, numpy's sum, mask and stable
    argsort over the known states, a quarter of MB's decision in the loop; one visit changes
    one count, moves one state a few places up the ranking, and changes which states are
    the N most visited far less often than that. The counts are whole numbers, so their
    running total is the sum's very float (exact below 2^53 visits), and the ranking is the
    stable sort's order, so the focus is the same states, and every plan the same bits.

    The focus size N needs the counts' entropy (Eq. 7), numpy's division, log2 and sum over
    the known states every decision (two thirds of a focus step when nothing moved): it is
    kept too, as ``S = Σ c·log2 c`` changed by one count's terms a visit (H = log2 T − S/T),
    and re-summed exactly every :attr:`RESYNC` visits so that its rounding errors stay far
    below :data:`FOCUS_MARGIN` however long the run. N is a step function of the entropy;
    only where the kept entropy's N before rounding is within the margin of a step could
    numpy's entropy give another N, and there numpy's entropy gives it (:meth:`focus_size`).
    """

    #: visits between exact re-summings of the kept ``Σ c·log2 c`` (the drift they allow is
    #: in :data:`FOCUS_MARGIN`'s bound)
    RESYNC = 1024

    def __init__(self) -> None:
        self.counts = _Growable(np.float64)  # the counts (the entropy's input)
        self.total = 0.0
        self.unvisited = 0  # known states never visited yet
        self.ranking: list[int] = []  # the states, most visited first
        self._count: list[int] = []  # the counts as ints (the ranking's comparisons)
        self.place: list[int] = []  # each state's place in the ranking (0: most visited)
        #: the latest place a state moved up from since :meth:`rank_moves_since` last asked,
        #: and the earliest it moved to (none: -1 and beyond every place)
        self._moved_from, self._moved_to = -1, 1 << 62
        self._terms: list[float] = []  # each count's c·log2 c (0 for 0 and 1)
        self._sum_terms = 0.0  # their sum, kept visit by visit
        self._since_resync = 0  # visits since it was last summed exactly
        self.exact_focus_sizes = 0  # focus sizes that needed numpy's entropy (tests)

    def grow(self, n_states: int) -> None:
        """Known states up to ``n_states``, each new one unvisited: last in the ranking (no
        visits, and a higher id than any before it)."""
        while self.counts.n < n_states:
            state = self.counts.append(0.0)
            self._count.append(0)
            self._terms.append(0.0)
            self.place.append(len(self.ranking))
            self.ranking.append(state)
            self.unvisited += 1

    def visit(self, state: int) -> None:
        """One more visit of a known ``state``: counted, and the state moved up the ranking
        past those it now outranks (fewer visits, or as many and a higher id)."""
        count, ranking, place = self._count, self.ranking, self.place
        self.counts.data[state] += 1.0
        self.total += 1.0
        c = count[state] = count[state] + 1
        if c == 1:
            self.unvisited -= 1
        term = c * math.log2(c)
        self._sum_terms += term - self._terms[state]
        self._terms[state] = term
        self._since_resync += 1
        if self._since_resync == self.RESYNC:
            self._sum_terms = math.fsum(self._terms)  # the terms' sum, correctly rounded
            self._since_resync = 0
        i = start = place[state]
        while i:
            ahead = ranking[i - 1]
            if count[ahead] > c or (count[ahead] == c and ahead < state):
                break
            ranking[i] = ahead
            place[ahead] = i
            i -= 1
        if i != start:
            ranking[i] = state
            place[state] = i
            self._moved_from = max(self._moved_from, start)
            self._moved_to = min(self._moved_to, i)

    def rank_moves_since(self) -> tuple[int, int]:
        """``(from, to)`` of the moves up the ranking since the last call: the latest place
        a state left and the earliest one reached (none: ``(-1, 2**62)``). The N most visited
        states changed only if ``to < N <= from`` (a move crossed the Nth place; with
        several moves this may also hold when none did), or N did."""
        moved = self._moved_from, self._moved_to
        self._moved_from, self._moved_to = -1, 1 << 62
        return moved

    def entropy(self) -> float:
        """:func:`visit_entropy` of the counts, the same bits: with every state visited, the
        mask of visited states takes them all, so it is not made."""
        visits = self.counts.view
        if self.total <= 0:
            return 0.0
        if self.unvisited:
            return visit_entropy(visits)
        p = visits / self.total
        return float(-_sum(p * np.log2(p)))

    def kept_entropy(self) -> float:
        """The counts' entropy from ``Σ c·log2 c`` kept: :meth:`entropy` to within
        :data:`FOCUS_MARGIN`'s bound, not its bits."""
        total = self.total
        if total <= 0:
            return 0.0
        return math.log2(total) - self._sum_terms / total

    def focus_size(self, sigma: float) -> int:
        """:func:`focus_size` of the counts, the same N: from :meth:`kept_entropy` when both
        ends of the margin around its N before rounding round up to the one N (numpy's
        entropy's lies between them, and rounding up is monotone), else from numpy's
        :meth:`entropy`."""
        n = self.counts.n
        if n < 2 or n > KEPT_ENTROPY_STATES:  # (one state: no entropy asked)
            return _focus_size(n, self.entropy, sigma)
        unrounded = _focus_unrounded(n, self.kept_entropy, sigma)
        low = _rounded_up(n, unrounded - FOCUS_MARGIN)
        if low == _rounded_up(n, unrounded + FOCUS_MARGIN):
            return low
        self.exact_focus_sizes += 1
        return _focus_size(n, self.entropy, sigma)


class _Growable:
    """A 1-D numpy array that grows by doubling."""

    def __init__(self, dtype: type, capacity: int = 256) -> None:
        self.data: np.ndarray = np.zeros(capacity, dtype=dtype)
        self.n = 0

    def append(self, value: float) -> int:
        if self.n == len(self.data):
            grown = np.zeros(2 * len(self.data), dtype=self.data.dtype)
            grown[: self.n] = self.data
            self.data = grown
        self.data[self.n] = value
        self.n += 1
        return self.n - 1

    @property
    def view(self) -> np.ndarray:
        return self.data[: self.n]


class FlexibleExpert(Expert):
    """MB: learns T and R, plans with bounded, focused value iteration."""

    name = "mb"
    Params = FlexibleParams

    def __init__(
        self,
        n_actions: int,
        params: FlexibleParams,
        rng: np.random.Generator,
        time_model: TimeModel,
    ) -> None:
        super().__init__(n_actions, params, rng, time_model)
        self.q = GrowingTable(n_actions, params.initial_value)
        self.r = GrowingTable(n_actions, 0.0)
        self.visits = VisitCounts()
        self.edge_sa = _Growable(np.int64)
        self.edge_next = _Growable(np.int64)
        self.edge_p = _Growable(np.float64)
        self._edge_of: dict[tuple[int, int], int] = {}
        self._edges_by_sa: dict[int, list[int]] = {}
        self.n_states = 0
        self.last_plan: dict[str, float] = {}
        #: plans made and their sweeps, over the expert's life (what a benchmark counts: a
        #: method wrapped from outside is not seen by callers compiled with mypyc)
        self.plans_made = 0
        self.sweeps_made = 0
        #: the focus kept (:meth:`focus_states`): N, the known states, the N most visited
        #: (ids ascending), and the focus for current states outside them
        self._focus: tuple[int, int, np.ndarray, dict[int, np.ndarray]] | None = None
        #: what the sub-model kept was made for: the focus, the edges and states known, and
        #: the focus's bytes
        self._sub_key: tuple[np.ndarray, int, int, bytes] | None = None
        self._sub: tuple[np.ndarray, ...] = ()

    # -- model learning ---------------------------------------------------------------
    def _know(self, n_states: int) -> None:
        if n_states > self.n_states:
            self.q.ensure(n_states)
            self.r.ensure(n_states)
            self.visits.grow(n_states)
            self.n_states = n_states

    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        if state >= self.n_states or next_state >= self.n_states:
            self._know(max(state, next_state) + 1)
        self.visits.visit(state)
        self.r.data[state, action] = reward  # R_t(S, A) = the last reward obtained
        if terminal:
            return  # a trial ended: no successor to learn
        sa = state * self.n_actions + action
        alpha = self.params.alpha
        p = self.edge_p.data
        edges = self._edges_by_sa.setdefault(sa, [])
        for other in edges:  # Eq. (5), other successors decay
            p[other] *= 1.0 - alpha
        e = self._edge_of.get((sa, next_state))
        if e is None:
            e = self.edge_sa.append(sa)
            self.edge_next.append(next_state)
            self.edge_p.append(alpha)  # T was 0: 0 + α(1 − 0)
            self._edge_of[(sa, next_state)] = e
            edges.append(e)
        else:
            self.edge_p.data[e] += alpha  # (1−α)T + α  ==  T + α(1 − T)

    def transition(self, state: int, action: int) -> dict[int, float]:
        """T(state, action, ·) as a dict, for inspection and tests."""
        sa = state * self.n_actions + action
        return {
            int(self.edge_next.data[e]): float(self.edge_p.data[e])
            for e in self._edges_by_sa.get(sa, [])
        }

    def reward(self, state: int, action: int) -> float:
        return float(self.r.data[state, action])

    # -- planning ---------------------------------------------------------------------
    def focus_states(self, current: int) -> np.ndarray:
        """Ids of the states to sweep, ascending: the N most visited (Eqs. 7-10; most visits
        first, the lower id first among ties) and ``current``.

        The N most visited are kept with their ids sorted while N and they stay (a state
        crossing the Nth place changes them: :meth:`VisitCounts.rank_moves_since`), and the
        focus for each current state outside them beside it; the arrays are never changed
        once made (the sub-model's structure is kept while its focus is the same array)."""
        n = self.n_states
        visits = self.visits
        moved_from, moved_to = visits.rank_moves_since()
        if not self.params.focus or n == 0:
            return np.arange(max(n, current + 1))
        k = visits.focus_size(self.params.sigma)
        if k >= n and current < n:
            k = n  # every known state: the ranking's order does not matter
        kept = self._focus
        if kept is None or kept[0] != k or kept[1] != n or moved_to < k <= moved_from:
            top = _frozen(np.array(sorted(visits.ranking[:k]), dtype=np.intp))
            kept = self._focus = (k, n, top, {})
        top, with_current = kept[2], kept[3]
        if current < n and visits.place[current] < k:
            return top
        focus = with_current.get(current)
        if focus is None:
            focus = with_current[current] = _frozen(
                np.append(top, current)
                if current >= n
                else np.insert(top, int(np.searchsorted(top, current)), current)
            )
        return focus

    def plan(self, current: int) -> dict[str, float]:
        """Value iteration on the focused sub-model, bounded by the planning budget."""
        prm = self.params
        measured = self.time_model.bounds_in_measured_time
        t0 = self.time_model.now_ns() if measured else 0  # the plan's whole time counts
        self._know(current + 1)
        n = self.n_states
        focus = self.focus_states(current)
        sa_focus, src, dst, edges = self._sub_model(focus)
        prob = self.edge_p.data[edges]
        # the tables' rows flattened, (state, action) by (state, action): the first n rows
        # are the first n·|A| elements, so a focused (state, action) is the same element
        q = self.q.data.reshape(-1)  # a view: the sweeps write into the table
        r = self.r.data.take(sa_focus)
        if not prm.warm_start:
            q[sa_focus] = prm.initial_value
        scale = prm.cost_scale  # sensitivity studies: how slow may MB be (docs/paper.md)
        # a slower computer (--time-scale under the modelled clock) charges each unit of work
        # more sim time, so fewer sweeps fit the budget (which is in sim seconds)
        clock = self.time_model.modelled_scale
        units = MB_SWEEP_S + MB_BACKUP_S * len(sa_focus) + MB_EDGE_S * len(src)
        sweep_cost = scale * units
        spent = scale * (MB_DECISION_S + MB_FOCUS_PER_STATE_S * n)
        budget_ns = self.time_model.real_budget_ns(prm.budget_s) if measured else 0
        sweeps = 0
        delta = math.inf
        state_values = self._state_values(n)
        printed = prm.backup == "printed"
        gamma, rows = prm.gamma, len(sa_focus)
        t_prev = t0
        self._last_sweep_ns = 0.0
        previous = q[sa_focus]  # what each sweep's values are compared with
        while sweeps < prm.max_sweeps:
            if measured:
                # no sweep starts unless the time spent plus one more sweep, as estimated
                # from the sweeps measured so far, fits the budget (the first one too)
                now = self.time_model.now_ns()
                if sweeps:
                    self._note_sweep_ns(now - t_prev, units)
                t_prev = now
                if now - t0 + self._sweep_estimate_ns(units) > budget_ns:
                    break
            elif (spent + sweep_cost) * clock > prm.budget_s:
                break
            v = state_values()
            future = np.bincount(src, weights=prob * v[dst], minlength=rows)
            new = np.maximum(r, gamma * future) if printed else r + gamma * future
            if rows:
                change = new - previous
                delta = float(_max(np.abs(change, out=change)))
            else:
                delta = 0.0
            q[sa_focus] = previous = new
            sweeps += 1
            spent += sweep_cost
            if delta < prm.tolerance:
                break
        self.plans_made += 1
        self.sweeps_made += sweeps
        self.last_plan = {
            "sweeps": sweeps,
            "backups": sweeps * len(sa_focus),
            "edges": sweeps * len(src),
            "focus": len(focus),
            "known": n,
            "converged": float(delta < prm.tolerance),
            "modelled_s": spent,
        }
        return self.last_plan

    _row_max: RowMax | None = None

    def _state_values(self, n: int) -> RowMax:
        """The sweeps' :class:`RowMax` of the first ``n`` states' values, kept while it views
        the table's first ``n`` rows (the table grows, and ``n`` with it, as states appear)."""
        kept = self._row_max
        if kept is None or kept.table.base is not self.q.data or len(kept.table) != n:
            kept = self._row_max = RowMax(self.q.data[:n])
        return kept

    #: measured process ns per modelled unit of sweep work (None: nothing measured yet);
    #: an estimate of what the next sweep costs, from the sweeps measured so far
    _ns_per_unit: float | None = None
    _last_sweep_ns: float = 0.0

    def _note_sweep_ns(self, dt_ns: int, units: float) -> None:
        rate = dt_ns / units
        prev = self._ns_per_unit
        self._ns_per_unit = rate if prev is None else 0.8 * prev + 0.2 * rate
        self._last_sweep_ns = float(dt_ns)

    def _sweep_estimate_ns(self, units: float) -> float:
        """What one more sweep will take (process ns): the larger of the last sweep measured
        in this plan and the running rate of all sweeps so far times this plan's work; before
        any sweep was measured, the modelled cost of the work (the reference machine's)."""
        if self._ns_per_unit is None:
            return units * 1e9
        return max(self._last_sweep_ns, self._ns_per_unit * units)

    def _sub_model(self, focus: np.ndarray) -> tuple[np.ndarray, ...]:
        """The focused sub-model's structure: its (state, action) rows, and for the edges out
        of them their local row, successor and index in the edge arrays.

        The structure changes only when the focus or the set of edges does, far less often
        than T's probabilities: it is kept between decisions (probabilities are gathered
        afresh each time).
        """
        kept, edges_n, n = self._sub_key, self.edge_sa.n, self.n_states
        # the focus kept is the same array while it stays (:meth:`focus_states`); another
        # array may still hold the same states
        if kept is not None and kept[1] == edges_n and kept[2] == n:
            if kept[0] is focus or kept[3] == focus.tobytes():
                return self._sub
        key = (focus, edges_n, n, focus.tobytes())
        n_a, n = self.n_actions, self.n_states
        sa_focus = (focus[:, None] * n_a + np.arange(n_a)).ravel()
        in_focus = np.zeros(n, dtype=bool)
        in_focus[focus] = True
        e_sa = self.edge_sa.view
        edges = np.flatnonzero(in_focus[e_sa // n_a])
        local = np.full(n * n_a, -1, dtype=np.int64)
        local[sa_focus] = np.arange(len(sa_focus))
        self._sub_key = key
        self._sub = (sa_focus, local[e_sa[edges]], self.edge_next.data[edges], edges)
        return self._sub

    def action_values(self, state: int) -> np.ndarray:
        self._know(state + 1)
        return self.q.data[state]

    def propose(self, state: int, n_states: int) -> Proposal:
        self._know(max(n_states, state + 1))
        plan = self.plan(state)
        # the row as Python floats (a copy: later plans change the table), what the softmax
        # and the layer's checks read (an array is made of them only if one is asked for)
        values = self.q.data[state].tolist()
        action, probs = choose_floats(values, self.params.tau, self.uniforms)
        # the plan's own dict (a new one every plan): its counts are the proposal's info
        return Proposal(action, values, probs, plan["modelled_s"], info=plan)
