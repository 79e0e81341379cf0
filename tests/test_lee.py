"""Lee, Shimojo & O'Doherty (2014)'s reliability-based arbitration (ARBITRATION.md §6): each
equation against numbers computed by hand (in the comments), one whole update of the
criterion, and its runs on the belt (both backends), the lever press and the two-step task."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from decision.base import Expert, Proposal
from decision.errors import ParameterError
from decision.layer import DecisionLayer
from decision.meta.lee import (
    NEGATIVE,
    POSITIVE,
    ZERO,
    LeeArbitration,
    LeeMix,
    LeeParams,
    dirichlet_moments,
    mb_reliability,
    mf_reliability_step,
    p_mb_step,
    spe_category,
    transition_rate,
)
from decision.softmax import softmax
from decision.timing import TimeModel
from habitbench_cli import main


def test_spe_categories_split_at_plus_minus_theta() -> None:
    assert [spe_category(x, 0.5) for x in (-0.6, -0.5, 0.0, 0.5, 0.51)] == [
        NEGATIVE,
        ZERO,  # |SPE| ≤ θ is near zero, both ends included
        ZERO,
        ZERO,
        POSITIVE,
    ]


def test_dirichlet_mean_variance_and_chi_mb_by_hand() -> None:
    # counts (zero, negative, positive) = (3, 0, 1): K = 3, M′ = 4, K + M′ = 7
    # m = (4/7, 1/7, 2/7)
    # v_k = (1 + n_k)(7 − 1 − n_k) / (7²·8) = (1 + n_k)(6 − n_k)/392 = (12, 6, 10)/392
    mean, var = dirichlet_moments(np.array([3, 0, 1]))
    assert mean == pytest.approx([4 / 7, 1 / 7, 2 / 7])
    assert var == pytest.approx([12 / 392, 6 / 392, 10 / 392])
    # m/v = (4/7)(392/12), (1/7)(392/6), (2/7)(392/10) = 56/3, 28/3, 56/5; sum = 196/5
    # χ_MB = (56/3)/(196/5) = 280/588 = 10/21 ≈ 0.476190
    assert mb_reliability(np.array([3, 0, 1])) == pytest.approx(10 / 21)
    # no event yet: m = 1/3 each, v = 1·2/(9·4) = 1/18 each, χ_MB = 1/3
    mean0, var0 = dirichlet_moments(np.zeros(3))
    assert mean0 == pytest.approx([1 / 3] * 3) and var0 == pytest.approx([1 / 18] * 3)
    assert mb_reliability(np.zeros(3)) == pytest.approx(1 / 3)


def test_the_window_keeps_the_last_m_events() -> None:
    lee = LeeArbitration(_experts(), LeeParams(window=2), np.random.default_rng(0), 2)
    for spe in (0.1, 0.9, 0.2):  # zero, positive, zero: the first leaves the window
        lee._observe_spe(spe)
    assert lee.counts.tolist() == [1, 0, 1]
    # K + M′ = 5; m_k/v_k = (K+M′)(K+M′+1)/(K+M′−1−n_k) = 30/(4 − n_k) = 10, 7.5, 10
    # χ_MB = 10/27.5 = 4/11 ≈ 0.363636
    assert lee.chi_mb == pytest.approx(4 / 11)


def test_chi_mf_update_by_hand() -> None:
    # 0.5 + 0.1·((1 − 0.4/1) − 0.5) = 0.5 + 0.1·0.1 = 0.51
    assert mf_reliability_step(0.5, -0.4, 0.1, 1.0) == pytest.approx(0.51)
    # |RPE|/RPE_max = 3/2 is clipped to 1: 0.5 + 0.1·(0 − 0.5) = 0.45
    assert mf_reliability_step(0.5, 3.0, 0.1, 2.0) == pytest.approx(0.45)
    # a perfect prediction: 0.2 + 0.5·(1 − 0.2) = 0.6
    assert mf_reliability_step(0.2, 0.0, 0.5, 1.0) == pytest.approx(0.6)


def test_transition_rates_by_hand() -> None:
    # α(0.4) with A = 1, B = 5: 1/(1 + e²) = 1/(1 + 7.389056) = 0.119203
    assert transition_rate(0.4, 1.0, 5.0) == pytest.approx(0.119203, abs=1e-6)
    # A = 0.5, B = 10, χ = 0.1: 0.5/(1 + e) = 0.5/3.718282 = 0.134471
    assert transition_rate(0.1, 0.5, 10.0) == pytest.approx(0.134471, abs=1e-6)
    # B = 0: A/2 whatever χ
    assert transition_rate(0.9, 2.0, 0.0) == pytest.approx(1.0)
    # falling in χ: the more reliable, the less switching
    assert transition_rate(0.9, 1.0, 5.0) < transition_rate(0.1, 1.0, 5.0)


def test_p_mb_step_with_clip_by_hand() -> None:
    # 0.6 + (0.2·0.4 − 0.1·0.6)·0.5 = 0.6 + 0.02·0.5 = 0.61
    assert p_mb_step(0.6, 0.2, 0.1, 0.5) == pytest.approx(0.61)
    # 0.9 + (2·0.1 − 0)·1 = 1.1, clipped to 1
    assert p_mb_step(0.9, 2.0, 0.0, 1.0) == 1.0
    # 0.1 + (0 − 2·0.1)·1 = −0.1, clipped to 0
    assert p_mb_step(0.1, 0.0, 2.0, 1.0) == 0.0


# -- one whole update, with stub experts -------------------------------------------------


@dataclass(frozen=True)
class _Gamma:
    gamma: float = 1.0


class _MF(Expert):
    name = "stub-mf"

    def __init__(self) -> None:
        super().__init__(2, _Gamma(), np.random.default_rng(0), TimeModel())
        self.values = {0: np.array([0.2, 0.2]), 1: np.array([0.5, 0.3])}

    def propose(self, state: int, n_states: int) -> Proposal:
        return Proposal(0, self.values[state], np.array([0.5, 0.5]), 4e-6, latency_s=4e-6)

    def learn(self, *args: object, **kwargs: object) -> None:
        pass


class _MB(_MF):
    name = "stub-mb"

    def __init__(self) -> None:
        super().__init__()
        self.values = {0: np.array([0.6, 0.0]), 1: np.array([0.0, 1.0])}

    def propose(self, state: int, n_states: int) -> Proposal:
        return Proposal(1, self.values[state], np.array([0.1, 0.9]), 1e-4, latency_s=1e-4)

    def transition(self, state: int, action: int) -> dict[int, float]:
        return {1: 0.8, 2: 0.2}


def _experts() -> dict[str, Expert]:
    return {"mf": _MF(), "mb": _MB()}


def _consult(experts: dict[str, Expert], state: int):  # type: ignore[no-untyped-def]
    return lambda role: experts[role].propose(state, 3)


def test_one_transition_moves_p_mb_as_computed_by_hand() -> None:
    experts = _experts()
    lee = LeeArbitration(experts, LeeParams(), np.random.default_rng(0), 2)
    d = lee.decide(0, _consult(experts, 0))  # nothing to process yet: P_MB = 0.5
    assert lee.p_mb == 0.5
    lee.learn(0, d.action, 0.0, 1, False, d)  # T(0, a, 1) was 0.8: SPE = 0.2, near zero
    lee.decide(1, _consult(experts, 1))
    # χ_MB: counts (1, 0, 0), K + M′ = 4, m/v = 4·5/(3 − n_k) = 10, 20/3, 20/3 → 3/7
    assert lee.chi_mb == pytest.approx(3 / 7)
    # RPE = 0 + 1·max(0.5, 0.3) − Q_MF(0, a) = 0.5 − 0.2 = 0.3
    # χ_MF = 0.5 + 0.1·((1 − 0.3) − 0.5) = 0.52
    assert lee.chi_mf == pytest.approx(0.52)
    # α = 1/(1 + e^{5·0.52}) = 1/(1 + 13.463738) = 0.069138
    # β = 1/(1 + e^{5·3/7}) = 1/(1 + 8.523756) = 0.105001
    assert lee.alpha == pytest.approx(0.069138, abs=1e-6)
    assert lee.beta == pytest.approx(0.105001, abs=1e-6)
    # P_MB = 0.5 + (0.069138·0.5 − 0.105001·0.5)·1 = 0.5 − 0.017931 = 0.482069
    assert lee.p_mb == pytest.approx(0.482069, abs=1e-6)


def test_a_trial_end_has_no_spe_and_drops_the_future_term() -> None:
    experts = _experts()
    lee = LeeArbitration(experts, LeeParams(), np.random.default_rng(0), 2)
    d = lee.decide(1, _consult(experts, 1))
    lee.learn(1, d.action, 1.0, 0, True, d)
    lee.decide(0, _consult(experts, 0))
    assert lee.counts.tolist() == [0, 0, 0] and lee.chi_mb == pytest.approx(1 / 3)
    # RPE = 1 − Q_MF(1, a): 1 − 0.5 = 0.5 (a0) or 1 − 0.3 = 0.7 (a1)
    rpe = 1.0 - experts["mf"].values[1][d.action]  # type: ignore[attr-defined]
    assert lee.chi_mf == pytest.approx(0.5 + 0.1 * ((1 - rpe) - 0.5))


def test_sample_mode_pays_mb_only_when_mb_controls_and_mix_mixes_values() -> None:
    experts = _experts()
    always_mb = LeeArbitration(experts, LeeParams(p_mb=1.0), np.random.default_rng(0), 2)
    d = always_mb.decide(0, _consult(experts, 0))
    assert (d.expert, d.action) == ("mb", 1) and d.latency_s == pytest.approx(4e-6 + 1e-4)
    never_mb = LeeArbitration(experts, LeeParams(p_mb=0.0), np.random.default_rng(0), 2)
    d = never_mb.decide(0, _consult(experts, 0))
    assert d.expert == "mf" and d.latency_s == pytest.approx(4e-6)
    mix = LeeMix(experts, LeeMix.Params(p_mb=0.25), np.random.default_rng(0), 2)
    d = mix.decide(0, _consult(experts, 0))
    # Q = 0.25·(0.6, 0) + 0.75·(0.2, 0.2) = (0.3, 0.15); softmax at τ = 0.05
    assert d.probs == pytest.approx(softmax(np.array([0.3, 0.15]), 0.05))
    assert d.expert == "mf" and d.latency_s == pytest.approx(4e-6 + 1e-4)


def test_an_mb_expert_without_a_transition_model_is_refused() -> None:
    with pytest.raises(ParameterError, match="transition"):
        DecisionLayer.build("lee", 2, 0, {"roles": {"mb": "kalman"}})


# -- runs --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["--decisions", "300"],
        ["--task", "lever-press", "--case", "moderate"],
        ["--task", "two-step", "--set", "task.trials=40"],
        pytest.param(["--backend", "bullet", "--decisions", "60"], marks=pytest.mark.bullet),
    ],
    ids=["belt-reference", "lever-press", "two-step", "belt-bullet"],
)
@pytest.mark.parametrize("controller", ["lee", "lee-mix"])
def test_lee_runs_on_every_task(controller: str, args: list[str], tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "--controller", controller, *args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["decisions"] > 0
