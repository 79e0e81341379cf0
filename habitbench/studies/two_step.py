"""The two-step study (Daw et al. 2011; ARBITRATION.md §7): controllers on the two-step task,
their signature read from the bags.

``python -m habitbench.studies.two_step --controllers mf,mb,random,lee --agents 20 --out DIR``:
for each controller, ``--agents`` seeded runs (agents) of the case (``regular``: 201 trials;
``long``: 1000), then

* **stay probabilities**: P(first-stage choice repeated) by the previous trial's reward
  (rewarded / unrewarded) × transition (common / rare), per agent, then their mean and SEM
  across agents (the classic four bars, ``two_step_<case>.png``);
* **the original's logistic regression**: per agent, ``stay ~ 1 + reward + transition +
  reward × transition`` (statsmodels ``Logit``; reward and transition coded ±1, rewarded and
  common = +1, as Daw et al. 2011), then across agents a two-sided one-sample t-test of each
  coefficient against 0 (scipy), its effect size d = mean/sd and the t-test's power at
  α = 0.05 for that d (statsmodels ``TTestPower``). Daw et al. fit a mixed-effects model; the
  two-stage summary (per agent, then across agents) is the same test in its classic form.

An agent whose stays are perfectly separated by the regressors (a deterministic chooser:
the maximum-likelihood coefficients are infinite) is fitted with a small ridge penalty
instead (statsmodels ``GLM(Binomial).fit_regularized``, ``alpha = RIDGE``); the report counts
such agents. Writes ``two_step_<case>.json``, ``.md`` (its command in its first line) and
``.png`` in ``--out``; the runs stay under ``--out/<case>/<controller>/seed<k>`` (a rerun
reuses them).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tasks.two_step import TwoStepTrials, trials_of_records

#: regression terms, in the design matrix's column order
TERMS = ("intercept", "reward", "transition", "reward:transition")
#: the four conditions of the previous trial: (rewarded, common)
CONDITIONS = (
    ("rewarded", "common", True, True),
    ("rewarded", "rare", True, False),
    ("unrewarded", "common", False, True),
    ("unrewarded", "rare", False, False),
)
#: ridge penalty of a perfectly separated agent's fit
RIDGE = 0.01
LABELS = {"mf": "MF", "mb": "MB", "random": "MB+MF random", "lee": "Lee 2014"}


@dataclass
class Signature:
    """One controller's signature over its agents."""

    agents: int
    stay: dict[str, dict[str, float]]  # condition -> mean, sem (across agents)
    coefficients: dict[str, dict[str, float]]  # term -> mean, sd, t, p, d, power
    penalized: int  # agents fitted with the ridge penalty (perfect separation)
    per_agent: list[list[float]]  # coefficients per agent, in TERMS order
    trials: int
    mb_share: float  # share of first-stage decisions under MB control


def stay_design(t: TwoStepTrials) -> tuple[np.ndarray, np.ndarray]:
    """(stay, X) of one agent's trials 1..n: stay = the first-stage choice repeats trial
    t − 1's; X = [1, reward, transition, reward × transition] of trial t − 1, coded ±1."""
    stay = (t.first_choice[1:] == t.first_choice[:-1]).astype(float)
    reward = np.where(t.rewarded[:-1], 1.0, -1.0)
    transition = np.where(t.common[:-1], 1.0, -1.0)
    x = np.column_stack([np.ones_like(reward), reward, transition, reward * transition])
    return stay, x


def stay_probabilities(t: TwoStepTrials) -> dict[str, float]:
    """P(stay) after each condition of the previous trial (NaN if it never occurred)."""
    stay, _ = stay_design(t)
    rew, com = t.rewarded[:-1], t.common[:-1]
    out = {}
    for r_name, c_name, r, c in CONDITIONS:
        mask = (rew == r) & (com == c)
        out[f"{r_name} {c_name}"] = float(stay[mask].mean()) if mask.any() else float("nan")
    return out


def fit_agent(t: TwoStepTrials) -> tuple[np.ndarray, bool]:
    """The agent's logistic regression coefficients (TERMS order), and whether the ridge
    fallback was needed (perfect or quasi-perfect separation, or no convergence)."""
    import statsmodels.api as sm
    from statsmodels.tools.sm_exceptions import (
        ConvergenceWarning,
        PerfectSeparationError,
        PerfectSeparationWarning,
    )

    stay, x = stay_design(t)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PerfectSeparationWarning)
        warnings.simplefilter("error", ConvergenceWarning)
        warnings.simplefilter("error", RuntimeWarning)
        try:
            fit = sm.Logit(stay, x).fit(disp=0, maxiter=200)
            params = np.asarray(fit.params, dtype=float)
            if np.isfinite(params).all() and np.abs(params).max() < 15:
                return params, False
        except (PerfectSeparationError, PerfectSeparationWarning, ConvergenceWarning,
                RuntimeWarning, np.linalg.LinAlgError):  # fmt: skip
            pass
    glm = sm.GLM(stay, x, family=sm.families.Binomial())
    fit = glm.fit_regularized(alpha=RIDGE, L1_wt=0.0)
    return np.asarray(fit.params, dtype=float), True


def signature(runs: Sequence[TwoStepTrials]) -> Signature:
    """Stay probabilities and the two-stage regression over a controller's agents."""
    from scipy.stats import ttest_1samp

    stays = [stay_probabilities(t) for t in runs]
    stay = {}
    for key in stays[0]:
        v = np.array([s[key] for s in stays])
        v = v[np.isfinite(v)]
        stay[key] = {"mean": float(v.mean()), "sem": float(v.std(ddof=1) / np.sqrt(len(v)))}
    fits = [fit_agent(t) for t in runs]
    coefs = np.array([c for c, _ in fits])
    out = {}
    for j, term in enumerate(TERMS):
        b = coefs[:, j]
        sd = float(b.std(ddof=1))
        res = ttest_1samp(b, 0.0)
        d = float(b.mean() / sd) if sd > 0 else float("inf")
        power = _power(d, len(b))
        out[term] = {
            "mean": float(b.mean()),
            "sd": sd,
            "t": float(res.statistic),
            "df": len(b) - 1,
            "p": float(res.pvalue),
            "d": d,
            "power": power,
        }
    first = np.concatenate([np.array(t.first_expert) == "mb" for t in runs])
    return Signature(
        agents=len(runs),
        stay=stay,
        coefficients=out,
        penalized=sum(p for _, p in fits),
        per_agent=coefs.tolist(),
        trials=int(min(t.trials for t in runs)),
        mb_share=float(first.mean()),
    )


def _power(d: float, n: int) -> float:
    """Power of the two-sided one-sample t-test at α = 0.05 for effect size ``d`` with ``n``
    agents. The noncentral t's tail underflows to NaN for very large effects (|d| ≳ 2.5 at
    n = 20), where the power is 1 to many digits: reported as 1."""
    from statsmodels.stats.power import TTestPower

    if not np.isfinite(d):
        return 1.0
    power = float(TTestPower().power(effect_size=abs(d), nobs=n, alpha=0.05))
    return power if np.isfinite(power) else 1.0


def agents_for_power(d: float, power: float = 0.8) -> float:
    """Agents a two-sided one-sample t-test at α = 0.05 needs to detect effect size ``d``."""
    from statsmodels.stats.power import TTestPower

    if not np.isfinite(d) or d == 0:
        return float("nan")
    return float(TTestPower().solve_power(effect_size=abs(d), power=power, alpha=0.05))


def _p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def markdown(results: dict[str, Signature], command: str, case: str) -> str:
    """The four stay probabilities and the regression, per controller."""
    any_sig = next(iter(results.values()))
    lines = [
        f"Command: `{command}`",
        "",
        f"Case `{case}`: {any_sig.trials} trials per agent, {any_sig.agents} agents per "
        "controller (seeds 0..n−1).",
        "",
        "Stay probability (mean ± SEM across agents) by the previous trial's outcome:",
        "",
        "| controller | rewarded common | rewarded rare | unrewarded common | unrewarded rare "
        "| MB share (stage 1) |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in results.items():
        cells = [f"{s.stay[k]['mean']:.3f} ± {s.stay[k]['sem']:.3f}" for k in s.stay]
        lines.append(f"| {LABELS.get(name, name)} | {' | '.join(cells)} | {s.mb_share:.2f} |")
    lines += [
        "",
        "Logistic regression per agent, `stay ~ 1 + reward + transition + reward × "
        "transition` (±1 coding), then a two-sided one-sample t-test of each coefficient "
        "across agents: mean coefficient (t, p; effect size d; power at α = 0.05).",
        "",
        "| controller | intercept | reward (MF) | transition | reward × transition (MB) "
        "| ridge fits |",
        "|---|---|---|---|---|---|",
    ]
    for name, s in results.items():
        cells = []
        for term in TERMS:
            c = s.coefficients[term]
            cells.append(
                f"{c['mean']:.3f} (t({c['df']}) = {c['t']:.2f}, p = {_p(c['p'])}; "
                f"d = {c['d']:.2f}; power {c['power']:.2f})"
            )
        lines.append(
            f"| {LABELS.get(name, name)} | {' | '.join(cells)} | {s.penalized}/{s.agents} |"
        )
    lines += [
        "",
        "Ridge fits: agents whose stays the regressors separate perfectly (infinite "
        f"maximum-likelihood coefficients), fitted with an L2 penalty of {RIDGE}.",
        "",
    ]
    return "\n".join(lines)


def figure(results: dict[str, Signature], path: Path, title: str) -> None:
    """The classic four bars per controller: P(stay) by reward, common vs rare."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 3.0), sharey=True, squeeze=False)
    for ax, (name, s) in zip(axes[0], results.items(), strict=True):
        for i, (colour, transition) in enumerate((("tab:blue", "common"), ("tab:red", "rare"))):
            keys = [f"rewarded {transition}", f"unrewarded {transition}"]
            ax.bar(
                np.arange(2) + (i - 0.5) * 0.36,
                [s.stay[k]["mean"] for k in keys],
                0.36,
                yerr=[s.stay[k]["sem"] for k in keys],
                color=colour,
                capsize=3,
                label=transition,
            )
        inter = s.coefficients["reward:transition"]["p"]
        main = s.coefficients["reward"]["p"]
        ax.set_title(
            f"{LABELS.get(name, name)}\nreward p={_p(main)}, R×T p={_p(inter)}", fontsize=8
        )
        ax.set_xticks([0, 1], ["rewarded", "unrewarded"])
        ax.set_ylim(0.0, 1.0)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("P(stay)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    # no software version in the file: the same numbers give the same bytes
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def read_trials(bag: Path) -> TwoStepTrials:
    """One agent's trials, from its bag's decision records."""
    from recording import read_whole_run

    return trials_of_records(json.loads(t) for t in read_whole_run(bag).texts)


def run_study(
    controllers: list[str],
    agents: int,
    case: str,
    sets: dict[str, str],
    out: Path,
    n_jobs: int = 1,
    progress: bool = False,
    command: str = "habitbench two-step ...",
    executor: str = "local",
    address: str | None = None,
) -> int:
    """Run ``agents`` seeds of each controller on the two-step task (finished runs are
    reused), then write ``two_step_<case>.{md,json,png}`` in ``out``; 1 if runs failed."""
    import sys

    from habitbench.loop.runner import RunSpec
    from habitbench.studies.parallel import run_many

    jobs = [
        (
            RunSpec(controller=c, task="two-step", case=case, seed=s, sets=sets),
            out / case / c / f"seed{s}",
        )
        for c in controllers
        for s in range(agents)
    ]
    for spec, _ in jobs[::agents]:  # every controller's settings, before any run
        spec.check()
    outcomes = run_many(jobs, n_jobs, progress, executor=executor, address=address, desc="two-step")
    failed = [o.error for o in outcomes if not o.ok]
    if failed:
        print(f"habitbench: {len(failed)} runs failed: {failed[0]}", file=sys.stderr)
        return 1
    results = {
        c: signature([read_trials(out / case / c / f"seed{s}" / "run.bag") for s in range(agents)])
        for c in controllers
    }
    stem = out / f"two_step_{case}"
    report = {c: vars(s) for c, s in results.items()}
    stem.with_suffix(".json").write_text(
        json.dumps({"command": command, "case": case, "sets": sets, "report": report}, indent=2)
        + "\n"  # fmt: skip
    )
    stem.with_suffix(".md").write_text(markdown(results, command, case))
    figure(results, stem.with_suffix(".png"), f"two-step, {case}, {agents} agents")
    print(markdown(results, command, case))
    return 0
