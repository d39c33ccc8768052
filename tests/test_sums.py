"""ibrl.core.sums: float sums that are the same on every Python version ibrl supports."""

from __future__ import annotations

import functools
import operator

from hypothesis import given
from hypothesis import strategies as st

from ibrl.core.evaluation import EvalEpisode
from ibrl.core.sums import sequential_sum

floats = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)


def test_the_sum_is_left_to_right_with_one_rounding_per_addition_on_every_version():
    # Python 3.12's compensated sum() gives 1.0 here; 3.11's, and this, 0.9999999999999999.
    assert sequential_sum([0.1] * 10) == 0.9999999999999999
    assert sequential_sum([1e16, 1.0, -1e16]) == 0.0  # compensated: 1.0
    assert sequential_sum([]) == 0.0 and sequential_sum(iter([2.5, 0.5])) == 3.0


@given(st.lists(floats, max_size=40))
def test_the_sum_is_a_running_total(values):
    assert sequential_sum(values) == functools.reduce(operator.add, values, 0.0)


def test_an_episodes_return_is_the_running_total_a_loop_keeps():
    rewards = [0.1] * 10 + [-0.7, 0.3]
    total = 0.0
    for r in rewards:
        total += r
    assert EvalEpisode(actions=[0] * len(rewards), rewards=rewards).ret == total
