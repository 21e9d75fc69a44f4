"""The statistics of the rank study (thesis §5.2.2): sample size, Levene's test, t-tests.

Pure functions on lists of evaluation scores (one score per fine-tuning run).

Sample size: the runs per group a two-sided two-sample t-test needs to detect
an effect of Cohen's d with the given power at significance alpha, from the
noncentral t distribution (exact for normal data; scipy only, no
statsmodels). The thesis states a 1% score difference as "d = 0.1" and
then finds 7 runs, which only fits a d computed from the observed spread;
:func:`sample_size` therefore takes the score difference and the scores of
the repeated runs and uses d = difference / their standard deviation.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from scipy import stats as sps

__all__ = [
    "LeveneResult",
    "PairTest",
    "SampleSize",
    "cohens_d",
    "levene_test",
    "pairwise_t_tests",
    "required_runs",
    "sample_size",
    "t_test_power",
]

_MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class SampleSize:
    """The outcome of a sample-size analysis."""

    runs: int
    """Runs needed per group."""
    effect_size: float
    """Cohen's d the runs detect."""
    std: float
    """The standard deviation of the repeated runs (sample, ddof 1)."""
    mean: float
    """Their mean score."""


@dataclass(frozen=True)
class LeveneResult:
    """Levene's test (median-centred, Brown-Forsythe) for equal variances."""

    statistic: float | None
    """W; None when it is infinite (every group's deviations are constant, but differ between groups)."""
    p_value: float
    """Probability of a W this large under equal variances."""
    equal_variances: bool
    """p >= alpha: the groups' variances may be taken as equal."""


@dataclass(frozen=True)
class PairTest:
    """A two-sample t-test between two groups."""

    a: str
    """First group."""
    b: str
    """Second group."""
    mean_difference: float
    """mean(a) - mean(b)."""
    statistic: float
    """t."""
    p_value: float
    """Two-sided p value."""
    significant: bool
    """p < alpha."""


def cohens_d(a: Sequence[float], b: Sequence[float]) -> float:
    """(mean a - mean b) / pooled standard deviation."""
    _need(a, 2, "a")
    _need(b, 2, "b")
    pooled = ((len(a) - 1) * statistics.variance(a) + (len(b) - 1) * statistics.variance(b)) / (
        len(a) + len(b) - 2
    )
    if pooled == 0:
        raise ValueError("both groups have zero variance: Cohen's d is undefined")
    return (statistics.fmean(a) - statistics.fmean(b)) / math.sqrt(pooled)


def t_test_power(d: float, runs: int, alpha: float = 0.05) -> float:
    """Power of a two-sided two-sample t-test with ``runs`` per group against effect ``d``."""
    if runs < 2:
        raise ValueError(f"runs must be at least 2, got {runs}")
    df = 2 * runs - 2
    critical = sps.t.ppf(1 - alpha / 2, df)
    shift = abs(d) * math.sqrt(runs / 2)
    return float(sps.nct.sf(critical, df, shift) + sps.nct.cdf(-critical, df, shift))


def required_runs(d: float, power: float = 0.9, alpha: float = 0.05) -> int:
    """The fewest runs per group whose t-test detects ``d`` with ``power`` at ``alpha``."""
    if d == 0 or not math.isfinite(d):
        raise ValueError(f"the effect size must be finite and non-zero, got {d}")
    if not (0 < power < 1 and 0 < alpha < 1):
        raise ValueError(f"power and alpha must be within (0, 1), got {power} and {alpha}")
    low, high = 2, 2
    while t_test_power(d, high, alpha) < power:  # grow, then bisect: power rises with the runs
        low, high = high, high * 2
        if high > _MAX_RUNS:
            raise ValueError(f"more than {_MAX_RUNS} runs needed for d = {d}")
    while low < high:
        middle = (low + high) // 2
        low, high = (middle + 1, high) if t_test_power(d, middle, alpha) < power else (low, middle)
    return low


def sample_size(
    scores: Sequence[float], difference: float = 0.01, power: float = 0.9, alpha: float = 0.05
) -> SampleSize:
    """Runs per group to detect a score ``difference`` given the spread of repeated runs' ``scores``."""
    _need(scores, 2, "scores")
    std = statistics.stdev(scores)
    if std == 0:
        # identical runs: any difference shows at once; a t-test still needs two per group
        return SampleSize(2, math.inf, 0.0, statistics.fmean(scores))
    d = difference / std
    return SampleSize(required_runs(d, power, alpha), d, std, statistics.fmean(scores))


def levene_test(groups: Mapping[str, Sequence[float]], alpha: float = 0.05) -> LeveneResult:
    """Levene's test over the groups (at least two, each with two or more scores)."""
    if len(groups) < 2:
        raise ValueError(f"Levene's test needs at least two groups, got {len(groups)}")
    for name, scores in groups.items():
        _need(scores, 2, name)
    if all(statistics.pvariance(s) == 0 for s in groups.values()):
        return LeveneResult(0.0, 1.0, True)  # scipy returns nan for all-constant groups
    result = sps.levene(*groups.values(), center="median")
    statistic = float(result.statistic)
    if math.isnan(statistic):
        # 0/0: every score sits as far from its group's median as every other (two runs per group
        # always do), so the spreads are identical
        return LeveneResult(0.0, 1.0, True)
    if math.isinf(statistic):
        return LeveneResult(None, 0.0, False)
    return LeveneResult(statistic, float(result.pvalue), bool(result.pvalue >= alpha))


def pairwise_t_tests(
    groups: Mapping[str, Sequence[float]], alpha: float = 0.05, *, equal_var: bool = True
) -> list[PairTest]:
    """Student's (or, ``equal_var=False``, Welch's) t-test for every pair of groups."""
    tests = []
    for (a, xs), (b, ys) in itertools.combinations(groups.items(), 2):
        _need(xs, 2, a)
        _need(ys, 2, b)
        diff = statistics.fmean(xs) - statistics.fmean(ys)
        if statistics.pvariance(xs) == 0 and statistics.pvariance(ys) == 0:
            t, p = (0.0, 1.0) if diff == 0 else (math.copysign(math.inf, diff), 0.0)
        else:
            result = sps.ttest_ind(xs, ys, equal_var=equal_var)
            t, p = float(result.statistic), float(result.pvalue)
        tests.append(PairTest(a, b, diff, t, p, p < alpha))
    return tests


def _need(values: Sequence[float], count: int, name: str) -> None:
    if len(values) < count:
        raise ValueError(f"{name} needs at least {count} scores, got {len(values)}")
