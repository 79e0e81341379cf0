"""Kalman Q-learning (KTD, Geist & Pietquin), the habitual expert of Keramati et al. (2011).

Every Q(s, a) has a Gaussian posterior: the mean vector ``Q`` over all (state, action)
parameters and their full covariance ``P``. One transition (s, a, r, s') is one Kalman update
whose observation is the reward, predicted by the unscented transform of
``r̂(θ) = θ(s,a) − γ·max_b θ(s',b)`` (``θ(s,a)`` alone on a terminal transition)::

    P   ← P + η·P                                   (prediction: values may drift)
    θ_0 = Q,  θ_±j = Q ± j-th column of chol((n+κ)·P)   j = 1..n,  n = |S|·|A|
    r̄   = Σ w_j r̂(θ_j)
    P_θr = Σ w_j (θ_j − Q)(r̂(θ_j) − r̄)
    P_r  = Σ w_j (r̂(θ_j) − r̄)² + P_n
    K = P_θr / P_r;   Q ← Q + K·(r − r̄);   P ← P − K·P_r·Kᵀ

Weights (``weights``): ``standard`` (the unscented transform's, they sum to 1):
``w_0 = κ/(n+κ)``, ``w_j = 1/(2(n+κ))``; ``lab``: the lab code's ``w_j = 1/(2n+κ)``, which
do not sum to 1 (kept to reproduce that code).

New states enter with mean ``initial_value`` and an independent ``initial_cov`` variance,
so ``n`` grows as the decision layer discovers states.

Square root (ARBITRATION.md §2): the lower Cholesky factor of ``(n+κ)P`` with the
parameters in their natural order (state id × |A| + action), as the shared spec and the
published replication use. The square root of the unscented transform is not unique, and
through the max another order gives other numbers: an earlier version ordered the observed
components first for speed, which changed the second update from the defaults on 2 states ×
2 actions from Q = [−0.440, 0.759, 0.643, −0.952] to [−0.460, 0.710, 0.612, −0.985].
That ordering is gone. The cost that remains is an O(n²) rank-one downdate of the factor
per update (the factor of P is kept: it grows block-diagonally with new states, scales with
the prediction step, and is downdated by √P_r·K; the Cholesky factor with a positive
diagonal is unique, so this is the same factor as a fresh factorisation, to rounding). r̂
reads only the k ≤ 1 + |A| observed components, so the 2n sigma points are evaluated on the
k observed rows of the factor, and the gain is one matrix-vector product.

:meth:`uncertainty` returns the posterior variances ``diag(P)`` of the state's actions: what
the VPI of :mod:`decision.meta.keramati` is computed from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from decision.base import Expert, Proposal, param
from decision.softmax import choose_floats
from decision.timing import MF_DECISION_S, TimeModel

WEIGHT_CONVENTIONS = ("standard", "lab")


@dataclass(frozen=True)
class KalmanParams:
    gamma: float = param(0.95, 0.0, 1.0, hi_open=True, doc="discount γ (Keramati: 0.95)")
    tau: float = param(
        1.0,
        0.0,
        None,
        lo_open=True,
        doc="softmax temperature 1/β of its own proposals (Keramati: β = 1)",
    )
    eta: float = param(
        1e-4,
        0.0,
        1.0,
        doc="prediction noise η: P ← P + η·P (at most 1: the covariance compounds by 1 + η "
        "a decision, so 10^6 overflows within ~50 decisions)",
    )
    obs_noise: float = param(0.05, 0.0, None, lo_open=True, doc="observation noise P_n")
    kappa: float = param(0.1, 0.0, None, lo_open=True, doc="sigma-point spread κ")
    initial_cov: float = param(1.0, 0.0, None, lo_open=True, doc="prior variance of a new Q")
    initial_value: float = param(0.0, doc="prior mean of a new Q")
    weights: str = param(
        "standard",
        choices=WEIGHT_CONVENTIONS,
        doc="sigma-point weights: standard (sum to 1) or lab (w_j = 1/(2n+κ))",
    )


def sigma_weights(n: int, kappa: float, convention: str = "standard") -> tuple[float, float]:
    """``(w_0, w_j)`` of the 2n+1 sigma points under the given convention."""
    if convention == "standard":
        return kappa / (n + kappa), 1.0 / (2.0 * (n + kappa))
    if convention == "lab":
        return kappa / (n + kappa), 1.0 / (2.0 * n + kappa)
    raise ValueError(f"unknown sigma-point weight convention {convention!r}")


class KalmanQExpert(Expert):
    """Habitual expert with Gaussian posteriors over Q (Kalman temporal differences)."""

    name = "kalman"
    Params = KalmanParams

    def __init__(
        self, n_actions: int, params: KalmanParams, rng: np.random.Generator, time_model: TimeModel
    ) -> None:
        super().__init__(n_actions, params, rng, time_model)
        self.q = np.zeros(0)
        self._cov = np.zeros((0, 0))
        self._chol: np.ndarray | None = np.zeros((0, 0))  # chol(P), lower, kept in step
        self.last_gain: np.ndarray | None = None

    @property
    def cov(self) -> np.ndarray:
        """The posterior covariance P of all Q parameters."""
        return self._cov

    @cov.setter
    def cov(self, value: np.ndarray) -> None:
        self._cov = np.asarray(value, dtype=float)
        self._chol = None  # set from outside: factorised afresh at the next update

    @property
    def n_states(self) -> int:
        return len(self.q) // self.n_actions

    def ensure(self, n_states: int) -> None:
        """Give every state id below ``n_states`` its prior mean and variance."""
        n_old = len(self.q)
        n_new = n_states * self.n_actions
        if n_new <= n_old:
            return
        q = np.full(n_new, self.params.initial_value)
        q[:n_old] = self.q
        cov = np.zeros((n_new, n_new))
        cov[:n_old, :n_old] = self._cov
        idx = np.arange(n_old, n_new)
        cov[idx, idx] = self.params.initial_cov
        if self._chol is not None:  # block-diagonal growth: the factor grows the same way
            chol = np.zeros((n_new, n_new))
            chol[:n_old, :n_old] = self._chol
            chol[idx, idx] = np.sqrt(self.params.initial_cov)
            self._chol = chol
        self.q, self._cov = q, cov

    def _row(self, state: int) -> slice:
        return slice(state * self.n_actions, (state + 1) * self.n_actions)

    def action_values(self, state: int) -> np.ndarray:
        """Posterior means μ(state, ·)."""
        self.ensure(state + 1)
        return self.q[self._row(state)].copy()

    def uncertainty(self, state: int) -> np.ndarray:
        """Posterior variances σ²(state, ·) (diagonal of P)."""
        self.ensure(state + 1)
        idx = np.arange(state * self.n_actions, (state + 1) * self.n_actions)
        return self.cov[idx, idx].copy()

    def propose(self, state: int, n_states: int) -> Proposal:
        values = self.action_values(state)
        action, probs = choose_floats(values, self.params.tau, self.uniforms)
        return Proposal(
            action, values, probs, MF_DECISION_S, info={"variance": self.uncertainty(state)}
        )

    def learn(
        self, state: int, action: int, reward: float, next_state: int, terminal: bool = False
    ) -> None:
        prm = self.params
        self.ensure(max(state, next_state) + 1)
        self._cov = self._cov * (1.0 + prm.eta)  # prediction step
        if self._chol is None:
            self._chol = _cholesky(self._cov)
        else:
            self._chol = self._chol * np.sqrt(1.0 + prm.eta)
        n = len(self.q)
        w0, wj = sigma_weights(n, prm.kappa, prm.weights)
        sa = state * self.n_actions + action
        nxt = (
            []
            if terminal
            else list(range(next_state * self.n_actions, (next_state + 1) * self.n_actions))
        )
        observed = [sa] + [i for i in nxt if i != sa]  # the components r̂ reads, sa first
        chol = np.sqrt(n + prm.kappa) * self._chol  # chol((n+κ)P), natural order: θ_±j
        rows = chol[observed]  # (k, n): the observed components of every column
        q = self.q
        q_obs = q[observed]
        where = np.array([observed.index(c) for c in nxt], dtype=int)
        r0 = _predict(q_obs[:, None], where, prm.gamma)[0]
        r_plus = _predict(q_obs[:, None] + rows, where, prm.gamma)  # r̂(Q + L_j), j = 1..n
        r_minus = _predict(q_obs[:, None] - rows, where, prm.gamma)  # r̂(Q − L_j)
        r_bar = w0 * r0 + wj * (r_plus.sum() + r_minus.sum())
        # θ_0 − Q = 0; θ_±j − Q = ±L_j
        p_theta_r = wj * (chol @ ((r_plus - r_bar) - (r_minus - r_bar)))
        p_r = (
            w0 * (r0 - r_bar) ** 2
            + wj * (((r_plus - r_bar) ** 2).sum() + ((r_minus - r_bar) ** 2).sum())
            + prm.obs_noise
        )
        gain = p_theta_r / p_r
        self.q = q + gain * (reward - r_bar)
        cov = self._cov - p_r * np.outer(gain, gain)
        self._cov = 0.5 * (cov + cov.T)  # keep it symmetric against rounding
        # chol(P − p_r·K·Kᵀ) by a rank-one downdate of chol(P): the same (unique) factor in
        # O(n²) instead of a factorisation in O(n³); afresh if rounding made it fail
        self._chol = _downdate(self._chol, np.sqrt(p_r) * gain)
        if self._chol is None:
            self._chol = _cholesky(self._cov)
        self.last_gain = gain


def _predict(theta_obs: np.ndarray, where: np.ndarray, gamma: float) -> np.ndarray:
    """r̂ = θ(s,a) − γ·max_b θ(s',b) for every column of ``theta_obs`` (rows: the observed
    components, θ(s,a) first; ``where``: the rows of (s',·), empty on a terminal step)."""
    if where.size == 0:
        return theta_obs[0].astype(float)
    return theta_obs[0] - gamma * theta_obs[where].max(axis=0)


_mul, _sub, _div = np.multiply, np.subtract, np.divide


def _downdate(chol: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    """The lower Cholesky factor of ``L·Lᵀ − v·vᵀ`` from ``L`` (hyperbolic rotations, column
    by column), or None when the result would not be positive definite.

    Each rotation is ``c = r/l_kk, s = v_k/l_kk``, then below the diagonal
    ``L[:, k] ← (L[:, k] − s·v)/c`` and ``v ← c·v − s·L[:, k]``. Done on ``Lᵀ``, whose row k is
    L's column k, contiguous, with the products written into buffers and the diagonal's
    scalars as Python floats: the same operations on the same numbers (a product's operands
    swapped, which IEEE arithmetic does not see), the same bits, in two thirds of the time
    of column slices and new arrays (it was most of a Kalman expert's learning: ~550 µs of
    ~680 with 150 state-actions)."""
    upper = chol.T.copy()  # row k: column k of L
    v = np.array(v, dtype=float)
    scratch = np.empty_like(v)
    n = len(v)
    for k in range(n):
        lkk, vk = float(upper[k, k]), float(v[k])
        r2 = lkk * lkk - vk * vk
        if not r2 > 1e-14 * lkk * lkk:
            return None
        r = math.sqrt(r2)  # (correctly rounded, as numpy's)
        c, s = r / lkk, vk / lkk
        upper[k, k] = r
        if k + 1 < n:
            col, rest, t = upper[k, k + 1 :], v[k + 1 :], scratch[k + 1 :]
            # (the output as the third argument: numpy parses a keyword's dearer, 0.7 µs a call)
            _mul(rest, s, t)  # s·v
            _sub(col, t, col)
            _div(col, c, col)  # the new column: (L[:, k] − s·v)/c
            _mul(rest, c, rest)  # c·v
            _mul(col, s, t)  # s·L[:, k]
            _sub(rest, t, rest)
    return np.ascontiguousarray(upper.T)  # (C order, as the factor was: its products' order)


def _cholesky(matrix: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor; a covariance that rounding made slightly indefinite is first
    projected back onto the positive-definite cone (eigenvalues clipped at 1e-12)."""
    try:
        return np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(matrix)
        fixed = (vecs * np.clip(vals, 1e-12, None)) @ vecs.T
        return np.linalg.cholesky(0.5 * (fixed + fixed.T))
