"""Wilson's score interval against published values and its defining property."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from demo2robot.evaluation import Z95, wilson_interval


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    [  # Wilson (1927) at 95 %, as tabulated by Newcombe (1998), Table I, method 3
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
    ],
)
def test_published_intervals(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=6e-5) and hi == pytest.approx(high, abs=6e-5)


@given(st.integers(1, 200).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_bounds_are_where_the_score_test_is_at_its_limit(kn):
    """The interval is the set of p whose score statistic |k - n p| / sqrt(n p (1 - p)) is at
    most z: at each inner bound it equals z."""
    k, n = kn
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    for p in (lo, hi):
        if 0.0 < p < 1.0:
            assert abs(k - n * p) / math.sqrt(n * p * (1 - p)) == pytest.approx(Z95, rel=1e-9)
    mirrored = wilson_interval(n - k, n)
    assert mirrored[0] == pytest.approx(1 - hi, abs=1e-12)


def test_edges_and_bad_counts():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(0, 10)[0] == 0.0
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)
