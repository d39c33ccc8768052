"""The policies' shortcut draws equal numpy's ``Generator.integers`` and ``random`` draw for draw, leaving the generator where they would.

:func:`ibrl.agents.policies.draw_below` re-implements the bounded draw of
``integers`` (Lemire's method on ``next_uint32``) and ``draw_uniform``
calls ``next_double`` directly, to skip numpy's array handling.  If numpy
ever changes either, these tests fail, instead of the policies silently
drawing other actions than before.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ibrl.agents.exploration import NoveltyBonus
from ibrl.agents.policies import EpsilonGreedy, draw_below, draw_uniform

BIT_GENERATORS = [np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937, np.random.Philox, np.random.SFC64]


@pytest.mark.parametrize("bit_generator", BIT_GENERATORS, ids=lambda b: b.__name__)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**63), bounds=st.lists(st.integers(1, 2**40), min_size=1, max_size=40),
       interleave=st.lists(st.sampled_from(["none", "random", "raw32", "integers64"]), min_size=1, max_size=40))
def test_draw_below_is_integers_draw_for_draw(bit_generator, seed, bounds, interleave):
    reference = np.random.Generator(bit_generator(seed))
    shortcut = np.random.Generator(bit_generator(seed))
    for i, n in enumerate(bounds):
        # other draws in between: the 32-bit buffer some bit generators keep must be shared the same way
        other = interleave[i % len(interleave)]
        if other == "random":
            assert reference.random() == draw_uniform(shortcut)
        elif other == "raw32":
            assert reference.integers(2**31) == shortcut.integers(2**31)
        elif other == "integers64":
            assert reference.integers(2**40) == shortcut.integers(2**40)
        assert draw_below(shortcut, n) == int(reference.integers(n))
    _assert_same_state(reference, shortcut)


def _assert_same_state(a, b):
    """Both generators go on with the same outputs (states hold arrays for some bit generators)."""
    assert a.integers(2**62, size=16).tolist() == b.integers(2**62, size=16).tolist()
    assert a.random(4).tolist() == b.random(4).tolist()


def test_draw_below_rejects_the_biased_outputs_as_integers_does():
    # a bound just above 2**31 rejects about half of the 32-bit outputs: the retry loop is exercised
    reference, shortcut = np.random.default_rng(7), np.random.default_rng(7)
    n = 2**31 + 12345
    assert [draw_below(shortcut, n) for _ in range(2000)] == [int(reference.integers(n)) for _ in range(2000)]
    _assert_same_state(reference, shortcut)


def test_draw_below_one_draws_nothing():
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    assert draw_below(rng, 1) == 0
    assert rng.bit_generator.state == before


@pytest.mark.parametrize("policy", [EpsilonGreedy(0.3), NoveltyBonus(beta=0.0, epsilon=0.3)], ids=["epsilon", "novelty"])
def test_policies_draw_the_actions_integers_would(policy, monkeypatch):
    """The policies with the shortcut choose what they chose with ``integers`` (ties and ε-random actions)."""
    import ibrl.agents.exploration as exploration
    import ibrl.agents.policies as policies
    from ibrl.core import InstanceChain, Neighbourhood, PolicyContext

    chain = InstanceChain(1, 4)
    chain.begin_episode(np.zeros(1))
    context = PolicyContext(chain, Neighbourhood((np.empty(0, np.int64),) * 4, (np.empty(0),) * 4, False))
    rng = np.random.default_rng(11)
    qs = [rng.integers(0, 3, size=4).astype(float) for _ in range(3000)]  # many ties

    def run():
        policy.seed(5)
        return [policy.select(q, False, context) for q in qs]

    fast = run()
    for module in (policies, exploration):
        monkeypatch.setattr(module, "draw_below", lambda generator, n: int(generator.integers(n)))
        monkeypatch.setattr(module, "draw_uniform", lambda generator: generator.random())
    assert run() == fast
    assert len(set(fast)) == 4
