"""The arbitration criteria: VPI, the KTD update, and each meta-controller's rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints

from decision.base import Proposal
from decision.errors import ParameterError
from decision.experts.kalman import KalmanParams, KalmanQExpert, sigma_weights
from decision.layer import DecisionLayer
from decision.meta.common import entropy_bits
from decision.meta.keramati import vpi
from decision.timing import TimeModel

# -- VPI ------------------------------------------------------------------------------


def _vpi_monte_carlo(
    mu: np.ndarray, var: np.ndarray, rng: np.random.Generator, n: int
) -> np.ndarray:
    """E[max(μ_a2 − Q_a1, 0)] and E[max(Q_ai − μ_a1, 0)] by sampling each Q."""
    order = np.argsort(-mu, kind="stable")
    a1, a2 = order[0], order[1]
    out = np.empty(len(mu))
    for i in range(len(mu)):
        q = rng.normal(mu[i], math.sqrt(var[i]), n)
        gain = mu[a2] - q if i == a1 else q - mu[a1]
        out[i] = np.maximum(gain, 0.0).mean()
    return out


def test_vpi_closed_form_matches_monte_carlo_within_one_percent():
    rng = np.random.default_rng(20110511)
    for _ in range(4):
        n_actions = int(rng.integers(2, 5))
        sd = rng.uniform(0.1, 1.0, n_actions)
        # gaps of at most ~1.2 sd keep each VPI well above sampling noise
        mu = rng.uniform(0.0, 1.0) - rng.uniform(0.0, 1.2, n_actions) * sd
        exact = vpi(mu, sd**2)
        sampled = _vpi_monte_carlo(mu, sd**2, rng, 2_000_000)
        np.testing.assert_allclose(exact, sampled, rtol=0.01)


def test_vpi_tends_to_zero_with_the_variance():
    mu = np.array([0.5, 0.3, 0.5])  # a tie at the top: VPI(a1) = σ/√(2π) exactly
    prev = np.inf
    for sd in (1.0, 0.3, 0.1, 0.01, 1e-4, 1e-8):
        v = vpi(mu, np.full(3, sd**2))
        assert v.max() <= sd / math.sqrt(2 * math.pi) + 1e-15
        assert v.max() < prev
        prev = v.max()
    assert prev < 1e-8
    assert np.array_equal(vpi(mu, np.zeros(3)), np.zeros(3))  # deterministic limit


def test_vpi_of_a_clear_best_action_is_its_known_value():
    # one action far ahead: only the second best's small chance of being better remains
    v = vpi(np.array([1.0, 0.0]), np.array([0.04, 0.04]))
    z = -1.0 / 0.2
    phi = math.exp(-z * z / 2) / math.sqrt(2 * math.pi)
    big_phi = 0.5 * math.erfc(-z / math.sqrt(2))
    expected = -1.0 * big_phi + 0.2 * phi
    np.testing.assert_allclose(v, [expected, expected], rtol=1e-12)


# -- KTD ------------------------------------------------------------------------------


def _expert(**params: object) -> KalmanQExpert:
    return KalmanQExpert(2, KalmanParams(**params), np.random.default_rng(0), TimeModel())


def _ktd_reference(
    q: np.ndarray,
    cov: np.ndarray,
    sa: int,
    nxt: list[int] | None,
    r: float,
    gamma: float,
    eta: float,
    p_n: float,
    kappa: float,
    weights: str,
) -> tuple[np.ndarray, np.ndarray]:
    """ARBITRATION.md §2, sigma point by sigma point, with filterpy's sigma points, the
    parameters in their natural order (the spec's square root)."""
    cov = cov + eta * cov
    n = len(q)
    points = JulierSigmaPoints(n, kappa).sigma_points(q, cov)
    w0, wj = sigma_weights(n, kappa, weights)
    w = np.array([w0] + [wj] * (2 * n))
    r_hat = np.array([p[sa] - (gamma * max(p[j] for j in nxt) if nxt else 0.0) for p in points])
    r_bar = float(w @ r_hat)
    p_theta_r = sum(w[j] * (points[j] - q) * (r_hat[j] - r_bar) for j in range(2 * n + 1))
    p_r = float(sum(w[j] * (r_hat[j] - r_bar) ** 2 for j in range(2 * n + 1))) + p_n
    k = p_theta_r / p_r
    return q + k * (r - r_bar), cov - p_r * np.outer(k, k)


def test_ktd_linear_case_by_hand():
    """Two states, one action each (so r̂ is linear): the update is the exact Kalman one.

    With P = I, η, γ: P_θr = (1+η)(1, −γ), P_r = (1+η)(1+γ²) + P_n, K = P_θr/P_r, and the
    sigma-point spread cancels (w_j·2(n+κ) = 1 under the standard weights).
    """
    gamma, eta, p_n = 0.9, 0.01, 0.05
    e = KalmanQExpert(
        1, KalmanParams(gamma=gamma, eta=eta, obs_noise=p_n), np.random.default_rng(0), TimeModel()
    )
    e.learn(0, 0, 1.0, 1)
    p_r = (1 + eta) * (1 + gamma**2) + p_n
    k = (1 + eta) * np.array([1.0, -gamma]) / p_r
    np.testing.assert_allclose(e.q, k * 1.0, rtol=1e-12)
    expected_cov = (1 + eta) * np.eye(2) - p_r * np.outer(k, k)
    np.testing.assert_allclose(e.cov, expected_cov, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(e.uncertainty(1), [expected_cov[1, 1]], rtol=1e-12)


def _hand_ktd(q, cov, sa, nxt, r, gamma=0.95, eta=1e-4, p_n=0.05, kappa=0.1):
    """ARBITRATION.md §2 written out with numpy alone: P ← P + ηP; θ_0 = Q, θ_±j = Q ± the
    j-th column of the lower Cholesky factor of (n+κ)P in the natural order; standard
    weights; r̂_j = θ_j(s,a) − γ·max_b θ_j(s',b); K = P_θr/P_r."""
    cov = cov + eta * cov
    n = len(q)
    chol = np.linalg.cholesky((n + kappa) * cov)
    sigmas = [q] + [q + chol[:, j] for j in range(n)] + [q - chol[:, j] for j in range(n)]
    w = [kappa / (n + kappa)] + [1 / (2 * (n + kappa))] * (2 * n)
    r_hat = [th[sa] - (gamma * max(th[i] for i in nxt) if nxt else 0.0) for th in sigmas]
    r_bar = sum(wi * ri for wi, ri in zip(w, r_hat, strict=True))
    p_theta_r = sum(
        wi * (th - q) * (ri - r_bar) for wi, th, ri in zip(w, sigmas, r_hat, strict=True)
    )
    p_r = sum(wi * (ri - r_bar) ** 2 for wi, ri in zip(w, r_hat, strict=True)) + p_n
    k = p_theta_r / p_r
    return q + k * (r - r_bar), cov - p_r * np.outer(k, k)


def test_ktd_natural_order_equals_hand_computation_over_two_updates():
    """2 states × 2 actions from the defaults (Q = 0, P = I): (S0, a1, r=1) → S1, then
    (S1, a0, r=0) → S0. The first update's P is diagonal, so any ordering agrees; the second
    starts from a correlated P, where the observed-first ordering of an earlier version gave
    Q = [−0.460, 0.710, 0.612, −0.985] instead."""
    e = _expert()
    e.learn(0, 1, 1.0, 1)
    q1, cov1 = _hand_ktd(np.zeros(4), np.eye(4), 1, [2, 3], 1.0)
    np.testing.assert_allclose(e.q, q1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(e.q, [0.0, 0.848082, -0.402839, -0.402839], atol=1e-6)
    e.learn(1, 0, 0.0, 0)
    q2, cov2 = _hand_ktd(q1, cov1, 2, [0, 1], 0.0)
    np.testing.assert_allclose(e.q, q2, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(e.cov, cov2, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(e.q, [-0.440194, 0.758852, 0.642557, -0.951932], atol=1e-6)
    np.testing.assert_allclose(np.diag(e.cov), [0.913327, 0.419272, 0.379976, 0.734761], atol=1e-6)


def test_ktd_kept_factor_is_the_cholesky_factor_of_p():
    """The factor downdated update by update (and grown with new states) is chol(P), as a
    fresh factorisation gives it, and the values equal those of a fresh factorisation."""
    rng = np.random.default_rng(5)
    steps = [
        (
            int(rng.integers(0, 1 + t // 20)),
            int(rng.integers(0, 2)),
            float(rng.normal()),
            int(rng.integers(0, 1 + t // 20)),
            bool(rng.random() < 0.1),
        )
        for t in range(300)
    ]
    e, fresh = _expert(), _expert()
    for s, a, r, s2, end in steps:
        e.learn(s, a, r, s2, end)
        fresh.cov = fresh.cov  # forget the factor: factorised afresh at this update
        fresh.learn(s, a, r, s2, end)
    assert len(e.q) >= 28
    np.testing.assert_allclose(e._chol @ e._chol.T, e.cov, atol=1e-10)
    np.testing.assert_allclose(e._chol, np.linalg.cholesky(e.cov), atol=1e-8)
    np.testing.assert_allclose(e.q, fresh.q, atol=1e-9)


def _downdate_by_columns(chol: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    """The rank-one downdate as first written: column slices of L, numpy scalars."""
    out, v = chol.copy(), v.copy()
    n = len(v)
    for k in range(n):
        lkk = out[k, k]
        r2 = lkk * lkk - v[k] * v[k]
        if not r2 > 1e-14 * lkk * lkk:
            return None
        r = np.sqrt(r2)
        c, s = r / lkk, v[k] / lkk
        out[k, k] = r
        if k + 1 < n:
            col = (out[k + 1 :, k] - s * v[k + 1 :]) / c
            v[k + 1 :] = c * v[k + 1 :] - s * col
            out[k + 1 :, k] = col
    return out


def test_ktd_downdate_is_the_column_by_column_one_bit_for_bit():
    """The downdate on the factor's transpose, into buffers, gives the very bits of the
    column-by-column rotations (and refuses the same indefinite results), in C order."""
    from decision.experts.kalman import _downdate

    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 17, 150):
        for trial in range(30):
            a = rng.normal(size=(n, n))
            chol = np.linalg.cholesky(a @ a.T + n * np.eye(n))
            scale = (0.2, 0.9, 3.0)[trial % 3]  # the largest may leave it indefinite
            v = scale * rng.normal(size=n) / math.sqrt(n)
            mine, theirs = _downdate(chol, v), _downdate_by_columns(chol, v)
            if theirs is None:
                assert mine is None
                continue
            assert mine is not None and mine.flags.c_contiguous
            assert mine.tobytes() == theirs.tobytes()


@pytest.mark.parametrize("weights", ["standard", "lab"])
def test_ktd_two_state_two_action_update_matches_reference(weights):
    rng = np.random.default_rng(3)
    e = _expert(gamma=0.95, eta=1e-4, obs_noise=0.05, kappa=0.1, weights=weights)
    e.ensure(2)
    a = rng.normal(size=(4, 4))
    e.q = rng.normal(size=4)
    e.cov = a @ a.T / 4 + 0.2 * np.eye(4)  # correlated, positive definite
    q0, cov0 = e.q.copy(), e.cov.copy()
    e.learn(0, 1, 1.0, 1)  # (S0, a1) -> S1: reads components 1 and (2, 3)
    q_ref, cov_ref = _ktd_reference(q0, cov0, 1, [2, 3], 1.0, 0.95, 1e-4, 0.05, 0.1, weights)
    np.testing.assert_allclose(e.q, q_ref, rtol=1e-10)
    np.testing.assert_allclose(e.cov, cov_ref, rtol=1e-9, atol=1e-12)
    q0, cov0 = e.q.copy(), e.cov.copy()
    e.learn(1, 0, 0.5, 0, terminal=True)  # a trial's end: r̂ = θ(s, a)
    q_ref, cov_ref = _ktd_reference(q0, cov0, 2, None, 0.5, 0.95, 1e-4, 0.05, 0.1, weights)
    np.testing.assert_allclose(e.q, q_ref, rtol=1e-10)
    np.testing.assert_allclose(e.cov, cov_ref, rtol=1e-9, atol=1e-12)


def test_sigma_weight_conventions():
    w0, wj = sigma_weights(4, 0.1, "standard")
    assert w0 + 8 * wj == pytest.approx(1.0)
    w0, wj = sigma_weights(4, 0.1, "lab")
    assert wj == pytest.approx(1 / 8.1)
    assert w0 + 8 * wj != pytest.approx(1.0)  # the lab's weights do not sum to 1
    assert _expert().params.weights == "standard"


def test_ktd_grows_with_new_states_and_shrinks_their_variance():
    e = _expert()
    assert np.array_equal(e.uncertainty(2), [1.0, 1.0])  # a new state: prior variance
    for _ in range(30):
        e.learn(0, 0, 1.0, 1, terminal=True)  # r̂ = θ(0, 0): a direct observation
    assert e.uncertainty(0)[0] < 0.05 / 30 * 1.1  # about P_n / n
    assert e.q[0] == pytest.approx(1.0, abs=0.01)
    assert e.uncertainty(0)[1] == pytest.approx(1.0 * (1 + 1e-4) ** 30)  # untouched, drifts
    for _ in range(30):
        e.learn(1, 1, 0.0, 0)  # S1 -> S0: constrains Q(1,1) − γ·max Q(0, ·)
    # the unscented max sees Q(0, 1)'s wide posterior: Q(1, 1) ends above γ·Q(0, 0)
    assert e.q[3] > 0.95 * e.q[0] and e.uncertainty(1)[1] < 0.5


# -- the criteria, on hand-made proposals ---------------------------------------------


def _layer(controller: str, **meta: object) -> DecisionLayer:
    params = {"meta": meta} if meta else None
    return DecisionLayer.build(controller, 2, seed=1, params=params)


def _stub(layer: DecisionLayer, role: str, values, latency: float, variance=None):
    """Replace an expert's answer with fixed values (and variances)."""
    expert = layer.experts[role]
    values = np.asarray(values, dtype=float)

    def propose(state: int, n_states: int) -> Proposal:
        probs = np.exp(values - values.max())
        return Proposal(int(np.argmax(values)), values.copy(), probs / probs.sum(), latency)

    expert.propose = propose  # type: ignore[method-assign]
    if variance is not None:
        expert.uncertainty = lambda s: np.asarray(variance, dtype=float)  # type: ignore


def test_keramati_deliberates_only_where_vpi_reaches_the_threshold():
    layer = _layer("keramati", tau_prior_s=0.5)
    meta = layer.meta
    _stub(layer, "mf", [1.0, 0.0], 4e-6, variance=[1e-6, 1.0])
    _stub(layer, "mb", [0.0, 5.0], 1e-3)
    meta.rate = 0.1  # threshold R̄·τ = 0.05
    d = layer.decide("s")
    v = vpi(np.array([1.0, 0.0]), np.array([1e-6, 1.0]))
    assert v[0] < 0.05 <= v[1]  # only action 1 is worth deliberating
    assert d.expert == "mb" and d.info["deliberated"] == 1
    assert d.latency_s == pytest.approx(4e-6 + 1e-3)  # MF, then MB: sequential
    assert d.probs[1] > 0.98  # MB's 5.0 for action 1, the habit's 1.0 for action 0
    assert meta.tau_s == pytest.approx(1e-3)  # τ is now MB's observed latency
    meta.rate = 1e6  # deliberation can never pay
    d = layer.decide("s")
    assert d.expert == "mf" and d.latency_s == pytest.approx(4e-6)
    assert d.info["deliberated"] == 0


def test_keramati_reward_rate_is_per_second():
    layer = _layer("keramati", sigma=0.5)
    _stub(layer, "mf", [0.0, 0.0], 4e-6, variance=[1.0, 1.0])
    _stub(layer, "mb", [0.0, 0.0], 1e-3)
    d = layer.decide("s")
    layer.learn("s", d.action, 2.0, "s", False, d)
    layer.decide("s", {"step_s": 0.5})
    assert layer.meta.rate == pytest.approx(0.5 * 2.0 / 0.5)


def test_keramati_refuses_a_habit_without_uncertainty():
    with pytest.raises(ParameterError, match="uncertainty"):
        DecisionLayer.build("keramati", 2, 0, {"roles": {"mf": "mf"}})


def test_uncertainty_takes_each_action_from_the_surer_expert():
    layer = _layer("uncertainty", prior_variance=1.0, noise_per_sweep=0.0)
    _stub(layer, "mf", [1.0, 1.0], 4e-6, variance=[0.1, 0.9])
    _stub(layer, "mb", [0.0, 3.0], 1e-3)
    # MB has seen neither action: σ²_MB = 1 > both: MB is not consulted
    d = layer.decide("s")
    assert d.expert == "mf" and d.latency_s == pytest.approx(4e-6)
    s = layer.state_id("s")
    for _ in range(3):  # n(s, 1) = 3 -> σ²_MB = 0.25 < 0.9, but > 0.1 for action 0
        layer.meta.learn(s, 1, 0.0, s, False, d)
    np.testing.assert_allclose(layer.meta.mb_variance(s), [1.0, 0.25])
    d = layer.decide("s")
    assert d.expert == "mb" and d.latency_s == pytest.approx(4e-6 + 1e-3)
    assert d.probs[1] > 0.99  # action 1's value is MB's 3.0, action 0's the habit's 1.0


def test_entropy_cost_scores_by_hand():
    layer = _layer("entropy-cost")
    meta = layer.meta
    meta._ensure(0)
    meta.probs["mf"][0] = [0.5, 0.5]  # H = 1 bit = H_max
    meta.probs["mb"][0] = [0.9, 0.1]
    meta.cost["mf"][0], meta.cost["mb"][0] = 1e-5, 1e-3
    h_mb = entropy_bits(np.array([0.9, 0.1]))
    raw = 0.3
    expected = -np.array([1.0 + math.exp(-raw) * 0.01, h_mb + math.exp(-raw) * 1.0])
    np.testing.assert_allclose(meta.scores(0, raw), expected, rtol=1e-12)


def test_entropy_cost_filters_and_prefers_the_cheap_confident_habit():
    layer = _layer("entropy-cost")
    _stub(layer, "mf", [20.0, 0.0], 4e-6)  # a sure habit
    _stub(layer, "mb", [20.0, 0.0], 1e-3)
    d = layer.decide("s")
    s = layer.state_id("s")
    expected_p = 0.4 * 0.5 + 0.6 * np.array([1.0, math.exp(-20.0)]) / (1 + math.exp(-20.0))
    np.testing.assert_allclose(layer.meta.probs["mf"][s], expected_p)
    assert layer.meta.cost["mf"][s] == pytest.approx(0.6 * 4e-6)
    assert d.expert == "mb"  # MB's cost in this state is still unknown (0): it is tried once
    assert layer.meta.cost["mb"][s] == pytest.approx(0.6 * 1e-3)
    for _ in range(5):  # now MB is known to cost 250 times more, and is no surer
        assert layer.decide("s").expert == "mf"


def test_entropy_only_picks_the_lower_filtered_entropy():
    layer = _layer("entropy")
    _stub(layer, "mf", [0.0, 0.0], 4e-6)  # undecided habit: H stays 1 bit
    _stub(layer, "mb", [20.0, 0.0], 1e-3)
    s = layer.state_id("s")
    layer.meta._ensure(s)
    layer.meta.probs["mb"][s] = [0.99, 0.01]
    assert layer.decide("s").expert == "mb"


def test_gating_learns_q_over_state_and_expert():
    layer = _layer("gating", alpha=0.5, gamma=0.5)
    meta = layer.meta
    _stub(layer, "mf", [1.0, 0.0], 4e-6)
    _stub(layer, "mb", [1.0, 0.0], 1e-3)
    d = layer.decide("a")
    k = ("mf", "mb").index(d.expert)
    sa, sb = layer.state_id("a"), layer.state_id("b")
    meta.g[sb] = [0.2, 0.6]
    layer.learn("a", d.action, 1.0, "b", False, d)
    assert meta.g[sa, k] == pytest.approx(0.5 * (1.0 + 0.5 * 0.6))
    assert meta.g[sa, 1 - k] == 0.0
    assert d.latency_s == pytest.approx(4e-6 if k == 0 else 1e-3)  # only the chosen one ran


def test_change_aware_hands_over_on_surprise_and_innovation():
    layer = _layer(
        "change-aware", start_with_mb=False, min_hold=3, fast_rate=0.5, slow_rate=0.1, floor=0.01
    )
    meta = layer.meta
    _stub(layer, "mf", [1.0, 0.0], 4e-6)
    _stub(layer, "mb", [1.0, 0.0], 1e-3)

    def step(reward: float, signals=None) -> str:
        d = layer.decide("s", signals)
        layer.learn("s", d.action, reward, "s", False, d)
        return d.expert

    gamma = layer.experts["mf"].params.gamma
    steady = 1.0 - gamma * 1.0  # the reward that makes δ = 0 for Q = 1 everywhere
    assert [step(steady) for _ in range(5)] == ["mf"] * 5
    assert meta.u_fast == pytest.approx(0.0, abs=1e-12)
    step(steady - 1.0)  # δ = −1: a surprise
    assert step(steady) == "mb" and meta.changes == 1
    experts = [step(steady) for _ in range(10)]  # the habit is right again: back to MF
    assert experts[0] == "mb" and experts[-1] == "mf"
    assert step(steady, {"belt_innovation": 4.0}) == "mb" and meta.changes == 2


@pytest.mark.parametrize("kind, reads", [("modelled", 0), ("none", 0), ("measured", 2)])
def test_the_process_clock_is_read_only_when_the_charge_uses_it(monkeypatch, kind, reads):
    """A proposal is charged its modelled cost under ``modelled`` (and nothing under
    ``none``) without reading the process clock; under ``measured`` the clock is read around
    the call and the charge is what it measured."""
    from decision.timing import MF_DECISION_S, TimeModel

    ticks = iter(range(1_000_000, 10_000_000, 2_500_000))  # each read 2.5 ms later
    calls: list[int] = []

    def fake_now() -> int:
        calls.append(1)
        return next(ticks)

    monkeypatch.setattr(TimeModel, "now_ns", staticmethod(fake_now))
    layer = DecisionLayer.build("mf", 3, seed=1, time_model=TimeModel(kind))
    d = layer.decide("s")
    assert len(calls) == reads
    expected = {"modelled": MF_DECISION_S, "none": 0.0, "measured": 2.5e-3}[kind]
    assert d.latency_s == pytest.approx(expected)
