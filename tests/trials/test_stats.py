"""Wilson intervals and the exact McNemar test against independent references."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import stats as sps

from palmcast.trials.errors import TrialsError
from palmcast.trials.stats import binom_tail_le, intervals_separated, mcnemar_exact, wilson


def test_wilson_known_values():
    iv = wilson(10, 20)
    assert iv.rate == 0.5
    assert iv.low == pytest.approx(0.2993, abs=1e-4)
    assert iv.high == pytest.approx(0.7007, abs=1e-4)
    assert wilson(0, 20).low == 0.0 and wilson(20, 20).high == 1.0
    assert wilson(0, 0) == (0, 0, 0.0, 1.0)


def test_wilson_matches_scipy():
    for k, n in [(1, 10), (3, 10), (7, 20), (19, 20), (0, 5)]:
        ci = sps.binomtest(k, n).proportion_ci(0.95, method="wilson")
        iv = wilson(k, n)
        assert iv.low == pytest.approx(ci.low, abs=1e-9)
        assert iv.high == pytest.approx(ci.high, abs=1e-9)


@given(st.integers(0, 200), st.integers(1, 200))
def test_wilson_contains_estimate(k, n):
    k = min(k, n)
    iv = wilson(k, n)
    assert 0.0 <= iv.low <= k / n <= iv.high <= 1.0


def test_wilson_rejects_bad_counts():
    with pytest.raises(TrialsError, match="0 <= k <= n"):
        wilson(5, 3)


def test_binom_tail_exact():
    for n in (1, 5, 17):
        for k in range(n + 1):
            assert binom_tail_le(k, n) == pytest.approx(sps.binom.cdf(k, n, 0.5), rel=1e-12)


def test_mcnemar_against_scipy_binomtest():
    a = [True] * 12 + [False] * 3 + [True] * 5 + [False] * 10
    b = [False] * 12 + [True] * 3 + [True] * 5 + [False] * 10
    t = mcnemar_exact(a, b)
    assert (t.a_only, t.b_only, t.both, t.neither) == (12, 3, 5, 10)
    assert t.p_value == pytest.approx(sps.binomtest(12, 15, 0.5).pvalue, rel=1e-12)
    g = mcnemar_exact(a, b, alternative="greater")
    assert g.p_value == pytest.approx(sps.binomtest(12, 15, 0.5, alternative="greater").pvalue, rel=1e-12)
    # Reversed roles: A worse than B is not significant one-sided.
    assert mcnemar_exact(b, a, alternative="greater").p_value > 0.9


def test_mcnemar_no_discordant_pairs():
    assert mcnemar_exact([True, False], [True, False]).p_value == 1.0


def test_mcnemar_rejects_unpaired():
    with pytest.raises(TrialsError, match="differ in length"):
        mcnemar_exact([True], [True, False])


def test_intervals_separated():
    assert intervals_separated(wilson(19, 20), wilson(1, 20))
    assert not intervals_separated(wilson(10, 20), wilson(12, 20))
    assert math.isclose(wilson(19, 20).rate, 0.95)
