"""The depth-limited tree search of Keramati et al. (2011) (ARBITRATION.md §2), by hand."""

from __future__ import annotations

import numpy as np
import pytest

from decision import DecisionLayer
from decision.experts.tree import TreeParams, TreeSearchExpert
from decision.timing import TimeModel


def _tree(**kw) -> TreeSearchExpert:
    return TreeSearchExpert(2, TreeParams(**kw), np.random.default_rng(0), TimeModel())


def test_published_parameters_are_the_defaults():
    p = TreeParams()
    assert (p.gamma, p.phi, p.rho, p.depth, p.cost_s) == (0.95, 0.5, 0.1, 3, 0.08)


def test_model_learning_by_hand():
    t = _tree()
    t.learn(0, 0, 0.0, 1)  # S0 + pl -> S1
    t.learn(1, 1, 1.0, 0)  # S1 + em -> S0, reward 1
    t.learn(1, 1, 1.0, 0)
    assert t.reward(1, 1) == pytest.approx(0.1 + 0.9 * 0.1)  # R̂ ← 0.9·R̂ + 0.1·r, twice
    assert t.transition(1, 1) == {0: pytest.approx(0.75)}  # 0.5, then 0.5·0.5 + 0.5
    t.learn(1, 1, 1.0, 1)  # another successor: the first decays by (1 − φ)
    assert t.transition(1, 1) == {0: pytest.approx(0.375), 1: pytest.approx(0.5)}


def test_tree_values_by_hand_with_habitual_leaves():
    t = _tree(depth=1)
    t.learn(0, 0, 0.0, 1)  # R̂(0,0) = 0,   p(0,0 → 1) = 0.5
    t.learn(1, 1, 1.0, 0)  # R̂(1,1) = 0.1, p(1,1 → 0) = 0.5
    leaves = {0: np.array([2.0, 1.0]), 1: np.array([0.0, 3.0])}
    t.leaf_values = leaves.__getitem__
    g = 0.95
    # depth 0 below (1, ·): Q(1,0;0) = 0 (no successor known), Q(1,1;0) = 0.1 + γ·0.5·max Q_H(0)
    q10, q11 = 0.0, 0.1 + g * 0.5 * 2.0
    # the root: Q(0,0;1) = 0 + γ·0.5·max(Q(1,0;0), Q(1,1;0)); Q(0,1;1) = 0 (nothing known)
    np.testing.assert_allclose(t.action_values(0), [g * 0.5 * max(q10, q11), 0.0])
    # from S1: Q(1,1;1) = 0.1 + γ·0.5·max(Q(0,0;0), Q(0,1;0)), Q(0,0;0) = γ·0.5·max Q_H(1)
    np.testing.assert_allclose(t.action_values(1), [0.0, 0.1 + g * 0.5 * (g * 0.5 * 3.0)])


def test_keramati_puts_the_habits_values_at_the_tree_leaves():
    layer = DecisionLayer.build(
        "keramati", 2, 0, {"roles": {"mb": "decision.experts.tree:TreeSearchExpert"}}
    )
    tree, habit = layer.experts["mb"], layer.experts["mf"]
    assert tree.leaf_values is not None
    habit.ensure(2)
    habit.q[:] = [0.3, 0.7, 0.2, 0.1]
    np.testing.assert_array_equal(tree.leaf_values(0), [0.3, 0.7])


def test_reward_source_task_reads_the_stated_outcome_value_before_experiencing_it():
    """The replication's computeGoalValue copies the task's true reward table at every call:
    a devaluation is known at once. With reward_source=task the tree plans with the task's
    stated outcome value on the pairs that delivered the outcome, R̂ elsewhere."""
    signals: dict[str, float] = {}
    t = _tree(depth=1)
    t.task_signals = lambda: signals
    t.learn(0, 0, 0.0, 1)  # S0 + pl -> S1: R̂ 0, p 0.5; no reward: not the outcome
    t.learn(1, 1, 1.0, 0)  # S1 + em -> S0, food 1: R̂(1,1) = 0.1; the outcome is here
    assert t.outcome_pairs == {(1, 1)}
    g = 0.95
    # no value stated yet: R̂ (0.1) as with reward_source=learned
    np.testing.assert_allclose(t.action_values(1), [0.0, 0.1 + g * 0.5 * 0.0])
    signals["outcome_value"] = -1.0  # the devaluation, stated before any devalued food
    # from S1: Q(1,1;1) = −1 + γ·0.5·max(Q(0,0;0), Q(0,1;0)); Q(0,0;0) = 0 + γ·0.5·max Q_H(1)
    # with no leaves (Q_H = 0): Q(0,0;0) = 0, so Q(1,1;1) = −1
    np.testing.assert_allclose(t.action_values(1), [0.0, -1.0])
    # from S0: Q(0,0;1) = 0 + γ·0.5·max(Q(1,0;0), Q(1,1;0)) = γ·0.5·max(0, −1 + 0) = 0
    np.testing.assert_allclose(t.action_values(0), [0.0, 0.0])
    signals["outcome_value"] = 2.0
    np.testing.assert_allclose(t.action_values(0), [g * 0.5 * 2.0, 0.0])
    assert t.reward(1, 1) == pytest.approx(0.1)  # R̂ itself is still learned


def test_reward_source_learned_ignores_the_stated_value():
    t = _tree(depth=0, reward_source="learned")
    t.task_signals = lambda: {"outcome_value": -1.0}
    t.learn(1, 1, 1.0, 0)
    np.testing.assert_allclose(t.action_values(1), [0.0, 0.1])


def test_keramati_connects_the_tasks_signals_to_the_tree():
    layer = DecisionLayer.build(
        "keramati", 2, 0, {"roles": {"mb": "decision.experts.tree:TreeSearchExpert"}}
    )
    tree = layer.experts["mb"]
    layer.decide(0, {"outcome_value": -1.0})
    assert tree.task_signals is not None
    assert tree.task_signals() == {"outcome_value": -1.0}


@pytest.mark.parametrize(("food", "press_wins"), [(1.0, True), (-1.0, False), (0.0, False)])
def test_after_devaluation_the_tree_is_indifferent_to_pressing_on_the_continuing_mdp(
    food, press_wins
):
    """Why the moderate press is not abandoned: on the replication's MDP (S0+pl → S1, every
    other pair → S0) a second press leaves S1 at no cost, so once the food is worth ≤ 0 the
    depth-3 tree values pl and em in S0 alike. With φ = 1 (p_T = 1 after one step) and
    leaves h0 = max Q_H(S0), h1 = max Q_H(S1), by hand (M_d = max_b Q(S0, b; d)):
    M0 = γ·max(h0, h1); M1 = γ²·max(h0, h1); Q(S0, em; 3) = γ·M2 = γ⁴·max(h0, h1) and
    Q(S0, pl; 3) = γ·max(Q(S1, pl; 2), Q(S1, em; 2)) = γ²·M1 = γ⁴·max(h0, h1) for food ≤ 0."""
    t = _tree(phi=1.0)
    t.learn(0, 0, 0.0, 1)  # S0 + pl -> S1
    t.learn(0, 1, 0.0, 0)  # S0 + em -> S0
    t.learn(1, 0, 0.0, 0)  # S1 + pl -> S0
    t.learn(1, 1, 1.0, 0)  # S1 + em -> S0 with the food: the outcome is here
    h = {0: np.array([5.3, 5.0]), 1: np.array([5.0, 5.8])}
    t.leaf_values = h.__getitem__
    t.task_signals = lambda: {"outcome_value": food}
    g = 0.95
    q_pl, q_em = t.action_values(0)
    if press_wins:
        assert q_pl > q_em
    else:
        assert q_pl == pytest.approx(q_em) == pytest.approx(g**4 * 5.8)
