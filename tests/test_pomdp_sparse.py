"""The sparse POMDP model (issue 13): same draws as the dense rows, rewards from rules, memory from the entries.

The oracle is the dense sampler :class:`POMDPEnv` used before the model went
sparse (:class:`DenseReference`, kept here): under the same seed both must
give the same states, observations and rewards, step for step, on every
shipped problem and on random models.  The reward rules are checked against
applying them in order to a dense array (the format's definition).
"""

from __future__ import annotations

import pickle
from bisect import bisect_right

import numpy as np
import pytest
from gymnasium.utils import seeding
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ibrl.envs.pomdp.model as model_module
from ibrl.envs.pomdp import PROBLEMS, POMDPEnv, POMDPModel, load_problem, parse_pomdp, write_pomdp
from ibrl.envs.pomdp.generate import random_sparse_model
from ibrl.envs.pomdp.model import POMDPModelError
from ibrl.envs.pomdp.rewards import RewardRules
from ibrl.envs.pomdp.sparse import SparseRows


class DenseReference:
    """The pre-sparse sampler: cumulative dense rows, one uniform draw and a bisect per draw."""

    def __init__(self, model: POMDPModel, reset_observation: str | int = "mean") -> None:
        def cdf(P):
            c = np.cumsum(P, axis=-1)
            c /= c[..., -1:]
            c[..., -1] = 1.0
            return c.tolist()

        S, Z = model.n_states, model.n_observations
        self.T, self.O, self.start = cdf(model.T), cdf(model.O), cdf(model.start)
        if reset_observation == "mean":
            self.O0 = cdf(model.O.mean(axis=0))
        elif reset_observation == "uniform":
            self.O0 = cdf(np.full((S, Z), 1.0 / Z))
        else:
            self.O0 = cdf(model.O[reset_observation])
        sign = 1.0 if model.values == "reward" else -1.0
        self.R = dense_rewards(model.R_rules) * sign

    def reset(self, seed):
        self.rng = seeding.np_random(seed)[0]
        self.s = bisect_right(self.start, self.rng.random())
        return bisect_right(self.O0[self.s], self.rng.random()), self.s

    def step(self, a):
        s = self.s
        s2 = bisect_right(self.T[a][s], self.rng.random())
        o = bisect_right(self.O[a][s2], self.rng.random())
        self.s = s2
        return o, float(self.R[a, s, s2, o]), s2


def dense_rewards(rules: RewardRules) -> np.ndarray:
    """Brute force: apply every rule in order to a full (A, S, S, Obs) array."""
    R = np.zeros(rules.shape)
    for i, p in enumerate(rules.patterns.tolist()):
        idx = tuple(slice(None) if x < 0 else x for x in p)
        V = np.broadcast_to(rules.block(i), (rules.shape[2], rules.shape[3]))
        if p[2] >= 0:
            V = V[p[2]]
            if p[3] >= 0:
                V = V[p[3]]
        elif p[3] >= 0:
            V = V[:, p[3]]
        R[idx] = V
    return R


def same_draws(model: POMDPModel, seed: int, n: int = 400, reset_observation="mean") -> None:
    env = POMDPEnv(model=model, max_episode_steps=0, reset_observation=reset_observation)
    ref = DenseReference(model, reset_observation)
    o, info = env.reset(seed=seed)
    assert (o, info["state"]) == ref.reset(seed)
    actions = np.random.default_rng(seed).integers(0, model.n_actions, n).tolist()
    for a in actions:
        o, r, _, _, info = env.step(a)
        assert (o, r, info["state"]) == ref.step(a)
    assert env.np_random.bit_generator.state == ref.rng.bit_generator.state  # the same number of draws


@pytest.mark.parametrize("name", sorted(PROBLEMS))
def test_shipped_problems_draw_exactly_as_the_dense_rows(name):
    m = load_problem(name)
    for seed in (0, 1, 7):
        for mode in ("mean", "uniform", 0):
            same_draws(m, seed, reset_observation=mode)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_sparse_models_draw_exactly_as_the_dense_rows(seed, monkeypatch):
    m = random_sparse_model(40, 3, 6, seed=seed, t_nonzeros=(1, 12), o_nonzeros=3)
    same_draws(m, seed, n=2000)
    monkeypatch.setattr(model_module, "COMPACT_LIMIT", 0)  # force the R: rules lookup in the env
    m_rules = random_sparse_model(40, 3, 6, seed=seed, t_nonzeros=(1, 12), o_nonzeros=3)
    with pytest.raises(POMDPModelError, match="too many axes"):
        m_rules.R_compact
    same_draws(m_rules, seed, n=2000)


def test_transition_frequencies_match_the_row():
    # a chi-square check of one sparse row, on top of the exact equality above
    m = random_sparse_model(50, 2, 4, seed=3, t_nonzeros=(8, 8), o_nonzeros=2)
    env = POMDPEnv(model=m, max_episode_steps=0)
    idx, p = m.T_rows.row(1, 5)
    counts = dict.fromkeys(idx.tolist(), 0)
    env.reset(seed=11)
    n = 20_000
    for _ in range(n):
        env.reset(options={"state": 5})
        counts[env.step(1)[4]["state"]] += 1  # never a state outside the row's nonzeros
    observed = np.array([counts[j] for j in idx.tolist()])
    chi2 = float(((observed - n * p) ** 2 / (n * p)).sum())
    assert observed.sum() == n and chi2 < 30.0  # 7 degrees of freedom: P(chi2 > 30) < 1e-4


# ---------------------------------------------------------------------------
# Rules and rows against brute force
# ---------------------------------------------------------------------------
@st.composite
def rule_sets(draw):
    A, S, Z = draw(st.integers(1, 3)), draw(st.integers(1, 4)), draw(st.integers(1, 3))
    patterns, blocks = [], []
    for _ in range(draw(st.integers(0, 8))):
        p = [draw(st.integers(-1, n - 1)) for n in (A, S, S, Z)]
        n2 = S if p[2] < 0 and draw(st.booleans()) else 1
        no = Z if p[3] < 0 and draw(st.booleans()) else 1
        vals = draw(st.lists(st.sampled_from([-2.0, 0.0, 1.5, 3.0]), min_size=n2 * no, max_size=n2 * no))
        patterns.append(p)
        blocks.append(np.array(vals).reshape(n2, no))
    return RewardRules((A, S, S, Z), patterns, blocks)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rule_sets())
def test_rules_evaluate_as_applied_in_order(rules):
    R = dense_rewards(rules)
    grid = np.indices(rules.shape).reshape(4, -1)
    np.testing.assert_array_equal(rules.values(*grid), R.ravel())
    look = pickle.loads(pickle.dumps(rules.lookup(-1.0)))  # the env's lookup pickles
    assert [look(*q) for q in grid.T.tolist()] == (-R).ravel().tolist()
    np.testing.assert_array_equal(np.broadcast_to(rules.compact(), rules.shape), R)


def test_sparse_rows_round_trip_and_validation():
    rng = np.random.default_rng(0)
    dense = rng.random((2, 3, 5)) * (rng.random((2, 3, 5)) < 0.4)
    rows = SparseRows.from_dense(dense)
    np.testing.assert_array_equal(rows.dense(), dense)
    assert rows.nnz == np.count_nonzero(dense) and rows == SparseRows.from_dense(dense.copy())
    np.testing.assert_allclose(rows.row_sums(), dense.sum(axis=2))
    with pytest.raises(ValueError, match="increase strictly"):
        SparseRows((1, 1, 3), [0, 2], [2, 1], [0.5, 0.5])
    with pytest.raises(ValueError, match="out of range"):
        SparseRows((1, 1, 3), [0, 1], [3], [1.0])
    with pytest.raises(AttributeError):
        rows.data = None


def test_expected_reward_from_the_nonzeros_matches_dense(monkeypatch):
    monkeypatch.setattr(model_module, "COMPACT_LIMIT", 0)
    m = random_sparse_model(30, 3, 5, seed=4, t_nonzeros=(2, 9), o_nonzeros=3)
    R = dense_rewards(m.R_rules)
    dense = np.einsum("ast,ato,asto->as", m.T, m.O, R)
    np.testing.assert_allclose(m.expected_reward(), dense, rtol=1e-12, atol=1e-12)
    assert m.reward(1, 2, 3, 4) == R[1, 2, 3, 4]


def test_large_model_round_trips_through_the_writer(monkeypatch):
    monkeypatch.setattr(model_module, "COMPACT_LIMIT", 0)
    m = random_sparse_model(80, 2, 5, seed=5, t_nonzeros=(2, 10))  # 80 x 80 > MATRIX_LIMIT, sparse: entry by entry
    text = write_pomdp(m)
    assert "T: 0 : 0 : " in text and "R: * : * : * : * -1.0" in text
    back = parse_pomdp(text)
    assert back == m and write_pomdp(back) == text


@pytest.mark.slow
def test_generated_1000_state_problem_loads_within_the_memory_bound():
    m0 = random_sparse_model()  # 1,000 states, 5 actions, 30 observations, 10-50 nonzeros per T row
    text = write_pomdp(m0)
    m = parse_pomdp(text)
    assert m == m0
    dense_bytes = 8 * 5 * 1000 * 1000 * 30  # what an (A, S, S, Obs) reward array takes: 1.2 GB
    assert m.nbytes <= 50 * 2**20 and m.nbytes * 100 < dense_bytes
    env = POMDPEnv(model=m)
    o, info = env.reset(seed=0)
    seen = set()
    for a in np.random.default_rng(0).integers(0, 5, 2000).tolist():
        s = info["state"]
        o, r, term, trunc, info = env.step(a)
        assert r == m.reward(a, s, info["state"], o)
        seen.add(r)
        if term or trunc:
            o, info = env.reset()
    assert len(seen) > 5  # several kinds of R: rules were hit
    assert m.nbytes <= 50 * 2**20 and "T" not in m._cache and "O" not in m._cache  # nothing went dense
    pickle.loads(pickle.dumps(env))  # the env (rules lookup included) still pickles
