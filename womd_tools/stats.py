"""Intervals the reports share: percentile bootstraps that resample whole groups
(scenarios), since the windows and decisions of one scenario are not independent."""

from __future__ import annotations

import numpy as np


def bootstrap_interval(
    values: np.ndarray, groups: np.ndarray, draws: int = 1000, seed: int = 0
) -> tuple[float, float]:
    """95 % interval of the mean of ``values`` when whole ``groups`` (scenarios) are
    resampled with replacement."""
    _, group = np.unique(groups, return_inverse=True)
    sums = np.bincount(group, weights=values)
    counts = np.bincount(group).astype(float)
    g = len(sums)
    picks = np.random.default_rng(seed).multinomial(g, np.full(g, 1.0 / g), size=draws)
    means = (picks @ sums) / np.maximum(picks @ counts, 1.0)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)
