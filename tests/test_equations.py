"""Eqs. (1)-(10) of Renaudo et al. (2014) against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decision import timing as T
from decision.base import build_params
from decision.experts.flexible import (
    FlexibleExpert,
    FlexibleParams,
    VisitCounts,
    _focus_unrounded,
    focus_size,
    visit_entropy,
)
from decision.experts.habitual import HabitualExpert, HabitualParams
from decision.softmax import sample_index, softmax
from decision.timing import TimeModel


def make_mf(**kw: float) -> HabitualExpert:
    p = build_params(HabitualParams, kw, "mf")
    return HabitualExpert(3, p, np.random.default_rng(0), TimeModel())


def make_mb(n_actions: int = 3, **kw: object) -> FlexibleExpert:
    p = build_params(FlexibleParams, kw, "mb")
    return FlexibleExpert(n_actions, p, np.random.default_rng(0), TimeModel())


def test_mf_one_q_learning_update_matches_hand_computation() -> None:
    mf = make_mf(alpha=0.1, gamma=0.9)
    mf.ensure(2)
    mf.w[0] = [0.0, 0.3, 0.0]
    mf.w[1] = [0.2, 0.5, 0.1]
    mf.learn(0, 1, 0.97, 1)
    # δ = 0.97 + 0.9·max(0.2, 0.5, 0.1) − 0.3 = 1.12 ; W(0,1) = 0.3 + 0.1·1.12
    assert mf.w[0][1] == pytest.approx(0.412, abs=1e-12)
    assert mf.last_delta == pytest.approx(1.12, abs=1e-12)
    # only the experienced state-action value moves
    assert [mf.w[0][0], mf.w[0][2]] == [0.0, 0.0]
    assert mf.w[1] == [0.2, 0.5, 0.1]


def test_mf_terminal_transition_drops_the_future() -> None:
    mf = make_mf(alpha=0.5, gamma=0.9)
    mf.ensure(2)
    mf.w[1] = [10.0, 10.0, 10.0]
    mf.learn(0, 2, 1.0, 1, terminal=True)
    assert mf.w[0][2] == pytest.approx(0.5)


def test_mf_values_are_one_hot_weights_plus_bias() -> None:
    mf = make_mf(bias=0.25, initial_value=-1.0)
    mf.ensure(5)
    mf.w[4] = [1.0, 2.0, 3.0]
    assert list(mf.action_values(4)) == [1.25, 2.25, 3.25]
    assert list(mf.action_values(7)) == [-0.75, -0.75, -0.75]  # new states grow the input
    proposal = mf.propose(4, 8)
    assert list(proposal.values) == [1.25, 2.25, 3.25]  # what it chose from, as an array
    assert proposal.values.dtype == np.float64
    assert proposal.probs.tolist() == softmax(proposal.values, mf.params.tau).tolist()


def test_proposals_and_decisions_read_as_arrays_whatever_they_were_given() -> None:
    """An expert may give its numbers as a list of floats (the built-in experts do: no array
    made when none is read): they read as the float64 array numpy makes of them, made once,
    and a decision that follows the expert reads the same probabilities; an array given is
    the array read. The layer checks a list as it checks an array: a NaN is a fault."""
    from decision.base import MetaController, Proposal
    from decision.errors import PluginFault
    from decision.layer import DecisionLayer

    p = Proposal(1, [0.5, 1.5, -2.0], [0.25, 0.75, 0.0], 4e-6)
    assert p.values.dtype == np.float64 and p.values.tolist() == [0.5, 1.5, -2.0]
    assert p.values is p.values and p.probs.tolist() == [0.25, 0.75, 0.0]
    d = MetaController.follow("mf", p)
    assert d.probs.tolist() == [0.25, 0.75, 0.0] and d.expert == "mf" and d.action == 1
    given = np.array([0.5, 0.5])
    assert Proposal(0, given, given, 0.0).values is given
    layer = DecisionLayer.build("mf", 3, 0)
    decision = layer.decide("s")
    assert decision.probs.dtype == np.float64 and decision.probs.sum() == pytest.approx(1.0)
    mf = layer.experts["mf"]
    mf.w[0] = [0.0, float("nan"), 1.0]
    with pytest.raises(PluginFault, match="non-finite action values"):
        layer.decide("s")


def test_mb_transition_and_reward_updates_eq5() -> None:
    mb = make_mb(alpha=0.5)
    mb.learn(0, 2, -0.03, 1)
    assert mb.transition(0, 2) == {1: 0.5}  # 0 + 0.5·(1 − 0)
    assert mb.reward(0, 2) == pytest.approx(-0.03)
    mb.learn(0, 2, 0.97, 2)
    # the observed successor: 0 + 0.5 ; the other decays: 0.5·(1 − 0.5)
    assert mb.transition(0, 2) == {1: 0.25, 2: 0.5}
    assert mb.reward(0, 2) == pytest.approx(0.97)  # the last reward obtained
    mb.learn(0, 2, 0.97, 2)
    assert mb.transition(0, 2) == {1: 0.125, 2: 0.75}  # 0.5 + 0.5·(1 − 0.5)


def _cycle_model(backup: str) -> FlexibleExpert:
    """3 states; action 0 cycles 0→1→2→0 with reward 1 on leaving 2; action 1 stays put."""
    mb = make_mb(
        n_actions=2,
        alpha=1.0,
        gamma=0.5,
        backup=backup,
        focus=False,
        budget_s=10.0,
        tolerance=1e-13,
        max_sweeps=10_000,
    )
    for s in range(3):
        mb.learn(s, 0, 1.0 if s == 2 else 0.0, (s + 1) % 3)
        mb.learn(s, 1, 0.0, s)
    return mb


def test_mb_converged_plan_standard_backup() -> None:
    mb = _cycle_model("standard")
    plan = mb.plan(0)
    assert plan["converged"] == 1.0
    # V2 = 1 + γ³V2 -> 8/7 ; V1 = γV2 ; V0 = γV1 ; Q(s,1) = γV(s)
    v = np.array([2 / 7, 4 / 7, 8 / 7])
    np.testing.assert_allclose(mb.q.data[:3, 0], v, atol=1e-9)
    np.testing.assert_allclose(mb.q.data[:3, 1], 0.5 * v, atol=1e-9)


def test_mb_converged_plan_printed_backup_eq6() -> None:
    mb = _cycle_model("printed")
    mb.plan(0)
    # Q(2,0) = max(1, γV0) = 1 ; Q(1,0) = max(0, γ·1) ; Q(0,0) = max(0, γ·0.5)
    np.testing.assert_allclose(mb.q.data[:3, 0], [0.25, 0.5, 1.0], atol=1e-9)
    np.testing.assert_allclose(mb.q.data[:3, 1], [0.125, 0.25, 0.5], atol=1e-9)


def test_mb_planning_stops_at_budget_and_keeps_approximate_values() -> None:
    mb = _cycle_model("standard")
    full = mb.plan(0)["sweeps"]
    # room for exactly one sweep of the 6 state-actions and 6 edges, from the cost constants
    one_sweep = T.MB_SWEEP_S + 6 * T.MB_BACKUP_S + 6 * T.MB_EDGE_S
    budget = T.MB_DECISION_S + 3 * T.MB_FOCUS_PER_STATE_S + 1.5 * one_sweep
    tight = make_mb(
        n_actions=2,
        alpha=1.0,
        gamma=0.5,
        backup="standard",
        focus=False,
        budget_s=budget,
        tolerance=1e-13,
    )
    for s in range(3):
        tight.learn(s, 0, 1.0 if s == 2 else 0.0, (s + 1) % 3)
        tight.learn(s, 1, 0.0, s)
    plan = tight.plan(0)
    assert plan["sweeps"] == 1 < full
    assert plan["converged"] == 0.0
    assert plan["modelled_s"] <= budget
    assert tight.q.data[2, 0] == pytest.approx(1.0)  # one sweep: R of (2, 0)


def test_mb_counts_its_plans_and_their_sweeps() -> None:
    """What floor.py reads (a wrapped ``plan`` would not be seen by a compiled caller)."""
    mb = _cycle_model("standard")
    assert (mb.plans_made, mb.sweeps_made) == (0, 0)
    first = mb.plan(0)["sweeps"]
    second = mb.plan(1)["sweeps"]  # converged already: fewer sweeps, still counted
    assert first > second >= 1
    assert (mb.plans_made, mb.sweeps_made) == (2, first + second)


def test_visit_entropy_ratio_and_focus_size_eqs7_to_10() -> None:
    visits = np.array([8, 4, 2, 1, 1, 0, 0, 0], dtype=float)
    # P = 1/2, 1/4, 1/8, 1/16, 1/16: H = 0.5·1 + 0.25·2 + 0.125·3 + 2·(1/16)·4 = 1.875 bits
    assert visit_entropy(visits) == pytest.approx(1.875)
    # R_c = 1.875 / log2(8) = 0.625 ; ω = 1/(1+e^-2) ; R_n = (1−ω) + ω·0.625 ; N = 8·R_n
    omega = 1 / (1 + math.exp(-0.25 * 8))
    r_n = (1 - omega) + omega * 0.625
    assert r_n == pytest.approx(0.669701, abs=1e-6)
    assert focus_size(visits, sigma=0.25) == math.ceil(8 * r_n) == 6
    # a uniform distribution keeps every state, a single state is its own focus
    assert focus_size(np.ones(10), sigma=0.25) == 10
    assert focus_size(np.array([3.0]), sigma=0.25) == 1


def test_focus_takes_most_visited_states_plus_current() -> None:
    mb = make_mb(sigma=0.25)
    mb._know(8)
    for state, count in enumerate([8, 4, 2, 1, 1, 0, 0, 0]):
        for _ in range(count):
            mb.visits.visit(state)
    np.testing.assert_array_equal(mb.focus_states(0), [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(mb.focus_states(7), [0, 1, 2, 3, 4, 5, 7])


def _focus_recomputed(counts: np.ndarray, sigma: float, current: int) -> np.ndarray:
    """The focus as MB computed it before it kept its ranking: numpy's stable argsort of the
    counts, the N most visited as a mask, and the current state."""
    n = len(counts)
    k = focus_size(counts, sigma)
    if k >= n and current < n:
        return np.arange(n)
    chosen = np.zeros(max(n, current + 1), dtype=bool)
    chosen[(-counts).argsort(kind="stable")[:k]] = True
    chosen[current] = True
    return chosen.nonzero()[0]


def test_kept_visit_counts_and_focus_are_those_recomputed_every_decision() -> None:
    """MB keeps its visits' total, ranking and focus as states are visited: over runs of
    visits to few and to many states, new states, ties and currents outside the focus, the
    focus is the one recomputed from the counts every time, the entropy the same bits, and
    the ranking numpy's stable argsort."""
    rng = np.random.default_rng(3)
    for sigma, spread in ((0.05, 3), (0.25, 12), (1.0, 40), (0.01, 200)):
        mb = make_mb(sigma=sigma)
        for step in range(600):
            n = min(2 + step // 6, spread)
            state = (
                int(rng.integers(n)) if rng.random() < 0.7 else int(rng.integers(max(1, n // 3)))
            )
            mb._know(n)
            if rng.random() < 0.9:  # (a state known, but not visited yet, sometimes)
                mb.visits.visit(state)
            counts = mb.visits.counts.view.copy()
            assert mb.visits.total == counts.sum()
            assert mb.visits.ranking == (-counts).argsort(kind="stable").tolist()
            assert mb.visits.entropy() == visit_entropy(counts)
            for current in (state, int(rng.integers(n)), n - 1, n + 2):
                mine = mb.focus_states(current)
                assert mine.dtype == np.intp and not mine.flags.writeable  # kept: never changed
                np.testing.assert_array_equal(mine, _focus_recomputed(counts, sigma, current))


def _visited(n: int, states: list[int]) -> VisitCounts:
    counts = VisitCounts()
    counts.grow(n)
    for state in states:
        counts.visit(state)
    return counts


SIGMAS = (0.0, 0.01, 0.05, 0.25, 1.0, 5.0)


def test_focus_size_from_the_kept_entropy_is_the_one_recomputed_every_decision() -> None:
    """MB keeps its visits' entropy (``Σ c·log2 c``, re-summed exactly every RESYNC visits)
    and takes N from it unless N could differ there: over random runs of visits to few and
    to many states, states added over time, ties, a long run, several σ, N at every step is
    the one recomputed from the counts with numpy's entropy; the kept entropy stays far
    inside the margin's bound, and numpy's is asked seldom."""
    rng = np.random.default_rng(11)
    asked = 0
    # (states at most, visits, share of visits to the first fifth of the states)
    for spread, steps, skew in (
        (2, 1500, 0.0),
        (3, 900, 0.0),
        (12, 3000, 0.3),
        (50, 20000, 0.6),
        (400, 4000, 0.9),
    ):
        visits = VisitCounts()
        for step in range(steps):
            n = min(1 + step // 4, spread)
            visits.grow(n)
            if step == 0 or rng.random() < 0.9:  # (a state known, not visited yet)
                few = rng.random() < skew
                visits.visit(int(rng.integers(max(1, n // 5) if few else n)))
            counts = visits.counts.view.copy()
            assert abs(visits.kept_entropy() - visit_entropy(counts)) < 1e-12
            for sigma in SIGMAS:
                assert visits.focus_size(sigma) == focus_size(counts, sigma)
                asked += 1
        assert visits.exact_focus_sizes < 0.01 * steps * len(SIGMAS)
    # ties: every state as often (H = log2 n: N = n), or one state alone (H = 0)
    for n in (2, 3, 7, 64):
        for states in (list(range(n)) * 30, [n - 1] * 200):
            visits = _visited(n, [])
            for state in states:
                visits.visit(state)
                counts = visits.counts.view
                for sigma in SIGMAS:
                    assert visits.focus_size(sigma) == focus_size(counts, sigma)
    # no state, one state (no entropy: H_max = 0), no visit yet
    for n in (0, 1, 5):
        for sigma in SIGMAS:
            assert _visited(n, []).focus_size(sigma) == focus_size(np.zeros(n), sigma)
            assert _visited(max(n, 1), [0] * 9).focus_size(sigma) == focus_size(
                np.array([9.0] + [0.0] * (n - 1)), sigma
            )


def _sigma_crossing(counts: np.ndarray, target: float) -> tuple[float, float]:
    """Two σ a float apart where N before rounding, with numpy's entropy of ``counts``,
    crosses ``target``: above it at the first, at or below at the second (it falls as σ
    grows)."""
    n, h = len(counts), visit_entropy(counts)

    def unrounded(sigma: float) -> float:
        return _focus_unrounded(n, lambda: h, sigma)

    lo, hi = 0.0, 50.0
    assert unrounded(lo) > target >= unrounded(hi)
    while (mid := (lo + hi) / 2) not in (lo, hi):
        lo, hi = (mid, hi) if unrounded(mid) > target else (lo, mid)
    return lo, hi


def test_focus_size_on_a_step_of_its_rounding_is_numpy_s() -> None:
    """Where N before rounding lands on an integer, or within 1e-12 of one, the kept entropy
    cannot tell which way it rounds up: numpy's entropy gives N, as it did every decision
    (the two σ a float apart round to N and N + 1)."""
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(80):
        n = int(rng.integers(3, 80))
        counts = rng.integers(0, 30, n).astype(float)
        counts[rng.integers(n)] += 1.0  # (some state visited)
        states = np.repeat(np.arange(n), counts.astype(int))
        visits = _visited(n, [int(s) for s in rng.permutation(states)])
        assert np.array_equal(visits.counts.view, counts)
        r_c = visit_entropy(counts) / math.log2(n)
        # σ from 0 to ∞ takes N before rounding from n·(1 + R_c)/2 down to n·R_c: the
        # integers between, the lowest, highest and middle one
        steps = range(max(1, math.floor(n * r_c) + 1), math.ceil(n * (1 + r_c) / 2))
        for j in {steps[0], steps[len(steps) // 2], steps[-1]} if steps else ():
            for target in (j - 5e-13, float(j), j + 5e-13):
                for sigma in _sigma_crossing(counts, target):
                    before = visits.exact_focus_sizes
                    n_focus = visits.focus_size(sigma)
                    assert n_focus == focus_size(counts, sigma)
                    assert visits.exact_focus_sizes == before + 1  # numpy's entropy asked
                    checked += 1
            above, on = _sigma_crossing(counts, float(j))
            assert (visits.focus_size(above), visits.focus_size(on)) == (j + 1, j)
    assert checked > 300


def test_softmax_is_stable_at_tiny_temperature_and_huge_values() -> None:
    values = np.array([1000.0, -1000.0, 999.99])
    with np.errstate(over="raise", invalid="raise"):
        p = softmax(values, 0.01)
    assert np.all(np.isfinite(p))
    assert p.sum() == pytest.approx(1.0)
    e = math.exp(-1.0)  # (999.99 − 1000)/0.01
    np.testing.assert_allclose(p, [1 / (1 + e), 0.0, e / (1 + e)], atol=1e-12)


def test_softmax_eq4_and_sampling() -> None:
    p = softmax(np.array([0.0, math.log(3.0)]), 1.0)
    np.testing.assert_allclose(p, [0.25, 0.75])
    assert sample_index(p, 0.2) == 0 and sample_index(p, 0.3) == 1
    with pytest.raises(ValueError):
        softmax(np.zeros(2), 0.0)


def test_softmax_and_sampling_on_floats_are_numpy_s_arithmetic_bit_for_bit() -> None:
    """Below 8 actions Eq. (4) and the draw run on Python floats; they must give numpy's
    very numbers with glibc's ``exp`` (the golden runs depend on every bit), checked against
    numpy's formula. numpy calls glibc's ``exp`` for float64 on a CPU without AVX-512; with
    AVX-512 it uses its own SIMD ``exp``, which differs by one ulp on ~5 % of arguments, so
    there the Python-float path is what keeps the runs those of every other machine."""
    rng = np.random.default_rng(3)
    glibc_exp = np.frompyfunc(math.exp, 1, 1)
    numpy_is_glibc = 0
    for n in (2, 3, 5, 7, 8, 11):  # 8 and 11 take numpy's own path
        for _ in range(2000):
            v = rng.normal(0.0, float(rng.choice([0.01, 1.0, 10.0])), n)
            tau = float(rng.choice([0.01, 0.05, 1.0]))
            z = (v - v.max()) / tau
            e_numpy = np.exp(z)
            e = glibc_exp(z).astype(np.float64) if n < 8 else e_numpy
            expected = e / e.sum()
            p = softmax(v, tau)
            assert p.dtype == np.float64 and np.array_equal(p, expected)
            if np.array_equal(e_numpy, e):  # this CPU's numpy exp is glibc's here
                numpy_is_glibc += 1
                assert np.array_equal(p, e_numpy / e_numpy.sum())
            else:  # numpy's SIMD exp: an ulp apart, never more
                assert np.all(np.abs(e_numpy - e) <= np.spacing(e))
            u = float(rng.random())
            c = np.cumsum(expected)
            drawn = min(int(np.searchsorted(c, u * c[-1], side="right")), n - 1)
            assert sample_index(p, u) == drawn
    assert numpy_is_glibc >= 2 * 2000  # numpy's own path (8 and 11) compares with itself
    assert sample_index(np.array([0.5, 0.5]), 0.5) == 1  # a tie goes right, as searchsorted


def test_choose_is_softmax_then_one_draw_bit_for_bit() -> None:
    """An expert's choice (``softmax.choose``) gives the probabilities ``softmax`` gives and
    the index ``sample_index`` draws from them with the generator's next uniform, on both
    paths (below 8 actions on floats, from 8 on numpy), and takes one draw."""
    from decision.softmax import choose

    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 7, 8, 12):
        for _ in range(500):
            v = rng.normal(0.0, float(rng.choice([0.01, 1.0, 30.0])), n)
            tau = float(rng.choice([0.01, 0.05, 1.0]))
            seed = int(rng.integers(2**32))
            mine, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
            action, probs = choose(v, tau, mine)
            expected = softmax(v, tau)
            assert probs.dtype == np.float64 and np.array_equal(probs, expected)
            assert action == sample_index(expected, theirs.random())
            assert mine.random() == theirs.random()  # one uniform taken, no more
    with pytest.raises(ValueError):
        choose(np.zeros(2), 0.0, rng)


def test_uniforms_are_the_generator_s_single_draws_bit_for_bit() -> None:
    """``Uniforms`` (an expert's draws, a block at a time) gives exactly what successive
    ``rng.random()`` calls give, across block boundaries, and choosing through it draws what
    choosing through the generator draws."""
    from decision.softmax import Uniforms, choose

    for seed in (0, 1, 2**31 + 5):
        single, blocked = np.random.default_rng(seed), Uniforms(np.random.default_rng(seed))
        n = 3 * Uniforms.BLOCK + 7
        assert [blocked.random() for _ in range(n)] == [single.random() for _ in range(n)]
    rng = np.random.default_rng(4)
    mine, theirs = Uniforms(np.random.default_rng(9)), np.random.default_rng(9)
    for _ in range(2 * Uniforms.BLOCK + 1):
        v, tau = rng.normal(0.0, 1.0, 3), 0.05
        a, p = choose(v, tau, mine)
        b, q = choose(v, tau, theirs)
        assert a == b and np.array_equal(p, q)


def test_row_max_is_numpy_s_row_reduction_bit_for_bit() -> None:
    """A sweep's state values (``RowMax``: the columns' running maximum up to
    ``ROW_MAX_COLUMNS`` actions) are the bytes of ``np.maximum.reduce(q, axis=1)``, with
    signed zeros, NaNs, infinities and subnormals among the values, for every table size and
    action count; and they follow the table as it changes in place."""
    from decision.experts.flexible import ROW_MAX_COLUMNS, RowMax

    rng = np.random.default_rng(11)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 5e-324, -5e-324])
    for n_states in (1, 2, 7, 8, 17, 50, 300):
        for n_actions in range(1, ROW_MAX_COLUMNS + 4):
            for trial in range(20):
                shape = (n_states, n_actions)
                q = rng.choice(special, shape) if trial % 2 else rng.standard_normal(shape)
                row_max = RowMax(q)
                assert row_max().tobytes() == np.maximum.reduce(q, axis=1).tobytes()
                q[:] = rng.choice(special, shape)  # a sweep's write: the views see it
                assert row_max().tobytes() == np.maximum.reduce(q, axis=1).tobytes()


def test_the_layer_s_checks_refuse_what_they_refused_before() -> None:
    """The decision layer's float fast paths accept and refuse what numpy's checks did."""
    from decision.layer import _all_finite, _is_distribution

    assert _all_finite(np.array([0.1, -2.0, 3.0]))
    for bad in (np.nan, np.inf, -np.inf):
        assert not _all_finite(np.array([0.1, bad, 3.0]))
    assert not _all_finite(np.array([1.0] * 9 + [np.nan]))  # numpy's path
    assert _is_distribution(np.array([0.25, 0.75]), 2)
    assert not _is_distribution(np.array([0.25, 0.75]), 3)  # one per action
    assert not _is_distribution((0.25, 0.75), 2)  # an array or a list, not a tuple
    for bad in ([np.nan, 0.5], [0.5, np.nan], [np.inf, 0.0], [-0.1, 1.1], [0.5, 0.6]):
        assert not _is_distribution(np.array(bad), 2), bad
        assert not _is_distribution(bad, 2), bad  # a list of floats, as the experts give
    # a built-in expert's floats (a Proposal makes them an array when read): the same checks
    assert _all_finite([0.1, -2.0, 3.0]) and _is_distribution([0.25, 0.75], 2)
    for bad in ([0.1, np.nan], [np.inf, 1.0], [0.0, -np.inf], ["x", 1.0], [None]):
        assert not _all_finite(bad), bad
    for bad in ([0.25, 0.75, 0.0], [], ["a", "b"], [0.5, None]):
        assert not _is_distribution(bad, 2), bad


def test_mb_kept_sub_model_plans_exactly_as_one_rebuilt_every_decision() -> None:
    """The focused sub-model's structure is kept between decisions; with new edges, new
    states and a moving focus along the way, the values stay bit-identical to rebuilding."""
    kept, rebuilt = make_mb(sigma=0.25, gamma=0.98), make_mb(sigma=0.25, gamma=0.98)
    rng = np.random.default_rng(5)
    s = 0
    for step in range(400):
        a, s2 = int(rng.integers(3)), int(rng.integers(min(2 + step // 12, 30)))
        r = float(rng.random() < 0.2)
        for mb in (kept, rebuilt):
            mb.learn(s, a, r, s2)
        rebuilt._sub_key = None  # forget the structure: rebuilt from scratch
        plans = kept.plan(s2), rebuilt.plan(s2)
        assert plans[0] == plans[1]
        np.testing.assert_array_equal(
            kept.q.data[: kept.n_states], rebuilt.q.data[: rebuilt.n_states]
        )
        s = s2
    assert kept.n_states == 30 and kept.edge_sa.n > 200  # the model really grew
