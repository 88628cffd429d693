"""Interval estimates for results over a few training seeds (numpy only).

* :func:`bootstrap_ci`: the percentile bootstrap interval of a statistic of per-seed scores
  (Efron and Tibshirani 1993, ch. 13): resample the seeds with replacement, recompute the
  statistic, take the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles.
* :func:`iqm`: the interquartile mean, the mean of the middle 50 % of the scores (the 25 %
  trimmed mean), which Agarwal et al., "Deep Reinforcement Learning at the Edge of the
  Statistical Precipice" (NeurIPS 2021, the rliable library) recommend over the mean (outlier
  runs) and the median (high variance with few runs). With ``n`` scores ``floor(n / 4)`` are cut
  from each end, as ``scipy.stats.trim_mean(x, 0.25)``; for ``n < 4`` it is the mean.
* :func:`summarize`: both, as one frozen :class:`Summary` per group of seeds.
* :func:`hierarchical_bootstrap_ci`: for scores with two levels (episodes within training
  seeds, e.g. success per evaluation episode): resample the seeds, then the episodes within each
  drawn seed (the two-stage bootstrap of Davison and Hinkley 1997, sec. 3.8), so the interval
  carries the spread between seeds as well as the finite number of episodes; with one seed it
  is the ordinary bootstrap over episodes.

With 3 seeds a bootstrap interval has only 10 distinct resamples of the mean, so it is coarse
(the interval spans the scores' range roughly); it is reported with the number of seeds so that
a reader can judge it, as rliable does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Summary", "bootstrap_ci", "hierarchical_bootstrap_ci", "iqm", "summarize",
           "wilson_interval"]


def _scores(values: ArrayLike, name: str = "values") -> NDArray[np.float64]:
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size == 0:
        raise ValueError(f"{name} must hold at least one score, got none")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x.tolist()}")
    return x


def iqm(values: ArrayLike) -> float:
    """Interquartile mean of ``values`` (the 25 % trimmed mean; the mean for fewer than 4)."""
    x = np.sort(_scores(values))
    cut = x.size // 4
    return float(x[cut:x.size - cut].mean())


def bootstrap_ci(values: ArrayLike, statistic: Callable[[NDArray[np.float64]], float] = np.mean,
                 *, confidence: float = 0.95, n_resamples: int = 10_000, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap interval ``(low, high)`` of ``statistic`` over the scores.

    Parameters
    ----------
    values : (n,) array_like
        One score per seed (finite).
    statistic : callable
        Maps a 1-D array of scores to a number (default the mean; :func:`iqm` for the IQM).
    confidence : float
        In (0, 1).
    n_resamples : int
        Bootstrap resamples, >= 100.
    seed : int
        Seed of the resampling (the interval is deterministic given it).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 100:
        raise ValueError(f"n_resamples must be >= 100, got {n_resamples}")
    x = _scores(values)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(int(n_resamples), x.size))
    stats = np.array([statistic(x[row]) for row in idx], dtype=float)
    lo, hi = np.quantile(stats, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


@dataclass(frozen=True, kw_only=True)
class Summary:
    """A metric over seeds.

    Attributes
    ----------
    n : int
        Number of seeds (scores).
    mean, mean_low, mean_high : float
        Mean and its percentile bootstrap interval (the metric's units).
    iqm, iqm_low, iqm_high : float
        Interquartile mean and its bootstrap interval.
    confidence : float
        Of both intervals.
    """

    n: int
    mean: float
    mean_low: float
    mean_high: float
    iqm: float
    iqm_low: float
    iqm_high: float
    confidence: float

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be >= 1, got {self.n}")
        if not (self.mean_low <= self.mean <= self.mean_high):
            raise ValueError(f"mean {self.mean} outside its interval "
                             f"[{self.mean_low}, {self.mean_high}]")

    def format(self, scale: float = 1.0, digits: int = 1) -> str:
        """``mean [low, high]`` scaled (e.g. 100 for a percentage)."""
        f = f"{{:.{digits}f}}"
        return (f"{f.format(scale * self.mean)} [{f.format(scale * self.mean_low)}, "
                f"{f.format(scale * self.mean_high)}]")


def summarize(values: ArrayLike, *, confidence: float = 0.95, n_resamples: int = 10_000,
              seed: int = 0) -> Summary:
    """Mean and IQM of per-seed scores with their bootstrap intervals."""
    x = _scores(values)
    m_lo, m_hi = bootstrap_ci(x, np.mean, confidence=confidence, n_resamples=n_resamples,
                              seed=seed)
    i_lo, i_hi = bootstrap_ci(x, iqm, confidence=confidence, n_resamples=n_resamples, seed=seed)
    mean = float(x.mean())
    # the quantiles of the resampled means bracket the sample mean up to rounding
    return Summary(n=int(x.size), mean=mean, mean_low=min(m_lo, mean), mean_high=max(m_hi, mean),
                   iqm=iqm(x), iqm_low=i_lo, iqm_high=i_hi, confidence=confidence)


def hierarchical_bootstrap_ci(groups: list[ArrayLike], *, confidence: float = 0.95,
                              n_resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """Two-stage percentile bootstrap interval of the grand mean of per-episode scores.

    Parameters
    ----------
    groups : list of (k_j,) array_like
        The per-episode scores of each training seed (e.g. 1.0 for success, 0.0 for failure).
    confidence, n_resamples, seed
        As in :func:`bootstrap_ci`.

    Returns
    -------
    (low, high) : the interval of the mean over seeds of each seed's mean score.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 100:
        raise ValueError(f"n_resamples must be >= 100, got {n_resamples}")
    xs = [_scores(g, f"groups[{j}]") for j, g in enumerate(groups)]
    if not xs:
        raise ValueError("groups must hold at least one seed's scores, got none")
    rng = np.random.default_rng(seed)
    n = len(xs)
    stats = np.zeros(int(n_resamples))
    for j in rng.integers(0, n, size=(int(n_resamples), n)).T:
        # column j of the draw: which seed fills slot j in every resample
        for g in range(n):
            rows = j == g
            k = int(rows.sum())
            if k:
                x = xs[g]
                stats[rows] += x[rng.integers(0, x.size, size=(k, x.size))].mean(axis=1)
    stats /= n
    lo, hi = np.quantile(stats, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def wilson_interval(successes: int, trials: int, *, confidence: float = 0.95
                    ) -> tuple[float, float]:
    """Wilson score interval of a success rate (Wilson 1927): unlike the percentile bootstrap
    it does not collapse onto 1 when (nearly) every trial succeeds, e.g. 98 of 100 gives
    [0.930, 0.994]."""
    from scipy.stats import norm

    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} of "
                         f"{trials}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / trials
    d = 1 + z * z / trials
    c = (p + z * z / (2 * trials)) / d
    h = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / d
    return float(max(0.0, c - h)), float(min(1.0, c + h))
