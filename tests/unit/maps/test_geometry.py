"""The nearest segment of a polyline, found without measuring every pair, against measuring
every pair."""

from __future__ import annotations

import numpy as np
import pytest

from womd_tools.geometry import nearest_on_segments


def every_pair(points, start, end, open_start, open_end):
    step = end - start
    rel = points[:, None] - start[None]
    u = (rel * step[None]).sum(-1) / np.maximum((step**2).sum(-1), 1e-12)
    u = np.clip(u, np.where(open_start, -np.inf, 0.0)[None], np.where(open_end, np.inf, 1.0)[None])
    gap = rel - u[..., None] * step[None]
    distance = np.sqrt((gap**2).sum(-1))
    k = distance.argmin(axis=1)  # ties: the lower index
    rows = np.arange(len(points))
    return distance[rows, k], k, u[rows, k]


@pytest.mark.parametrize("extended", [False, True], ids=["closed", "ends extended"])
def test_the_pruned_search_is_the_search_of_every_pair(extended):
    rng = np.random.default_rng(7)
    for trial in range(150):
        count, n = int(rng.integers(1, 40)), int(rng.integers(1, 30))
        line = np.cumsum(rng.normal(size=(count + 1, 2)), axis=0)
        start, end = line[:-1], line[1:]
        open_start, open_end = np.zeros(count, bool), np.zeros(count, bool)
        open_start[0] = open_end[-1] = extended
        points = rng.normal(size=(n, 2)) * 5 + line.mean(axis=0)
        k = min(3, n, count + 1)
        points[:k] = line[:k]  # on vertices: ties between the segments that meet there
        got = nearest_on_segments(points, start, end, open_start, open_end)
        want = every_pair(points, start, end, open_start, open_end)
        for ours, theirs in zip(got, want, strict=True):
            np.testing.assert_array_equal(ours, theirs, err_msg=f"trial {trial}")
