"""Success-rate statistics: Wilson intervals and exact paired tests.

All functions are exact and deterministic (no sampling), so the report that
prints them is byte-stable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, NamedTuple

from palmcast.trials.errors import TrialsError

Z95 = 1.959963984540054  # two-sided 95% normal quantile


class Interval(NamedTuple):
    """A proportion k/n with its confidence interval [low, high] (fractions in [0, 1])."""

    k: int
    n: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        """The point estimate k/n (0 when n is 0)."""
        return self.k / self.n if self.n else 0.0


def wilson(k: int, n: int, z: float = Z95) -> Interval:
    r"""Wilson score interval for k successes in n trials (``scipy.stats.binomtest``'s ``proportion_ci``).

    .. math::
        \tilde p = \frac{\hat p + z^2/2n}{1 + z^2/n},\qquad
        h = \frac{z}{1 + z^2/n}\sqrt{\frac{\hat p(1-\hat p)}{n} + \frac{z^2}{4n^2}}

    giving ``[p̃ − h, p̃ + h]``, at the confidence level ``2Φ(z) − 1`` (95% by default).
    With n = 0 the interval is the whole [0, 1]; at k = 0 (k = n) the bound is exactly 0 (1).
    """
    from scipy import stats as sps

    if n < 0 or k < 0 or k > n:
        raise TrialsError(f"wilson: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return Interval(0, 0, 0.0, 1.0)
    level = 2.0 * float(sps.norm.cdf(z)) - 1.0
    ci = sps.binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    low = 0.0 if k == 0 else max(0.0, float(ci.low))
    high = 1.0 if k == n else min(1.0, float(ci.high))
    return Interval(k, n, low, high)


def binom_tail_le(k: int, n: int) -> float:
    """P(X <= k) for X ~ Binomial(n, 1/2), computed exactly with integers."""
    if k < 0:
        return 0.0
    k = min(k, n)
    return sum(math.comb(n, i) for i in range(k + 1)) / 2**n


class PairedTest(NamedTuple):
    """Exact McNemar (sign) test on paired binary outcomes.

    ``a_only``: pairs where only A succeeded; ``b_only``: only B; ``both`` and
    ``neither`` are the concordant pairs (they carry no information on the difference).
    """

    n_pairs: int
    a_only: int
    b_only: int
    both: int
    neither: int
    p_value: float


def mcnemar_exact(
    a: Sequence[bool],
    b: Sequence[bool],
    alternative: Literal["two-sided", "greater"] = "two-sided",
) -> PairedTest:
    r"""Exact McNemar test of A vs B on the same seeds (a[i], b[i] one pair).

    Under H0 the discordant pairs split evenly: with d = a_only + b_only,
    a_only ~ Binomial(d, 1/2). Two-sided: p = min(1, 2·P(X <= min(a_only, b_only)));
    ``greater`` (A better than B): p = P(X >= a_only) = P(X <= b_only). Computed by
    ``scipy.stats.binomtest(a_only, d, 1/2, alternative)``, exact.
    With binary outcomes this is exactly the sign test on the paired differences.
    """
    if len(a) != len(b):
        raise TrialsError(f"mcnemar_exact: paired outcomes differ in length ({len(a)} vs {len(b)})")
    if alternative not in ("two-sided", "greater"):
        raise TrialsError(f"mcnemar_exact: alternative {alternative!r}; valid: 'two-sided', 'greater'")
    a_only = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    b_only = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    both = sum(1 for x, y in zip(a, b, strict=True) if x and y)
    neither = len(a) - a_only - b_only - both
    d = a_only + b_only
    if d == 0:
        p = 1.0
    else:
        from scipy import stats as sps

        p = float(sps.binomtest(a_only, d, 0.5, alternative=alternative).pvalue)
    return PairedTest(len(a), a_only, b_only, both, neither, p)


def intervals_separated(x: Interval, y: Interval) -> bool:
    """True when the two intervals do not overlap."""
    return x.low > y.high or y.low > x.high
