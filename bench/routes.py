"""Route quality of prepared outputs: what the planner and the network are given.

Run on demand, on the output folders of stage jobs (windows + maps)::

    .venv/bin/python bench/routes.py outputs/sample outputs/synth_small

Per output: the share of AV windows whose reference route lies within 1 m (mean distance of
the logged 5 s future to it; windows without one count as not), the AV windows without a
reference route, routes that duplicate another route of the same agent (every common
waypoint within 0.5 m), routes that lie on a longer route of the same agent (every waypoint
within 0.5 m of its polyline: the same road, started later), the AV windows whose logged
future leaves every AV route by more than 1.75 m somewhere (half a 3.5 m lane), and the
largest |curvature| on a valid waypoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl

KEYS = ["scenario_id", "window_index"]


def _read(out: Path) -> pl.DataFrame:
    windows = pl.read_parquet(f"{out}/windows/**/*.parquet", hive_partitioning=True).select(
        *KEYS, "future_x", "future_y", "future_valid"
    )
    maps = pl.read_parquet(f"{out}/maps/**/*.parquet", hive_partitioning=True).select(
        *KEYS, "av_reference_route", "route_x", "route_y", "route_valid", "route_curvature"
    )
    return windows.join(maps, on=KEYS)


def _grid(frame: pl.DataFrame, column: str) -> np.ndarray:
    return np.asarray(frame.get_column(column).to_list())


def _to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` ``(n, 2)`` to the polyline ``line`` ``(m, 2)``."""
    if len(line) == 1:
        return np.hypot(*(points - line[0]).T)
    a, b = line[:-1], line[1:]
    ab = b - a
    t = ((points[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab**2).sum(-1), 1e-12)
    nearest = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return np.hypot(*(points[:, None] - nearest).transpose(2, 0, 1)).min(axis=1)


def measure(out: Path) -> dict[str, float]:
    frame = _read(out)
    fx, fy, fv = (_grid(frame, c)[:, 0] for c in ("future_x", "future_y", "future_valid"))
    rx, ry, rv = (_grid(frame, c) for c in ("route_x", "route_y", "route_valid"))  # (W,S,R,P)
    ref = frame.get_column("av_reference_route").to_numpy()
    within = 0
    for k in range(len(ref)):
        if ref[k] < 0 or not fv[k].any():
            continue
        pts = np.stack([rx[k, 0, ref[k]], ry[k, 0, ref[k]]], -1)[rv[k, 0, ref[k]]]
        future = np.stack([fx[k], fy[k]], -1)[fv[k].astype(bool)]
        d = np.hypot(*(future[:, None] - pts[None]).transpose(2, 0, 1)).min(axis=1).mean()
        within += d <= 1.0
    duplicates = 0
    for k, s in zip(*np.nonzero(rv.any(axis=(2, 3))), strict=True):
        routes = np.flatnonzero(rv[k, s].any(axis=1))
        for i in routes:
            for j in routes[routes < i]:
                both = rv[k, s, i] & rv[k, s, j]
                if abs(int(rv[k, s, i].sum()) - int(rv[k, s, j].sum())) > 1 or not both.any():
                    continue
                gap = np.hypot(rx[k, s, i] - rx[k, s, j], ry[k, s, i] - ry[k, s, j])[both]
                duplicates += gap.max() <= 0.5
    contained = 0
    for k, s in zip(*np.nonzero(rv.any(axis=(2, 3))), strict=True):
        routes = np.flatnonzero(rv[k, s].any(axis=1))
        lines = [np.stack([rx[k, s, i], ry[k, s, i]], -1)[rv[k, s, i]] for i in routes]
        for i, inner in enumerate(lines):
            contained += any(
                len(inner) <= len(outer) and _to_polyline(inner, outer).max() <= 0.5
                for j, outer in enumerate(lines)
                if j != i
            )
    leaves_lane = 0
    for k in range(len(ref)):
        future = np.stack([fx[k], fy[k]], -1)[fv[k].astype(bool)]
        routes = np.flatnonzero(rv[k, 0].any(axis=1))
        if not len(future) or not len(routes):
            continue
        lines = [np.stack([rx[k, 0, i], ry[k, 0, i]], -1)[rv[k, 0, i]] for i in routes]
        offset = np.min([_to_polyline(future, line) for line in lines], axis=0)
        leaves_lane += offset.max() > 1.75
    curvature = np.abs(_grid(frame, "route_curvature"))[rv]
    return {
        "windows": len(ref),
        "within_1m": within / max(len(ref), 1),
        "no_reference": float((ref < 0).mean()),
        "duplicates": duplicates,
        "contained": contained,
        "leaves_lane": leaves_lane,
        "routes": int(rv.any(axis=3).sum()),
        "max_abs_curvature": float(curvature.max()) if curvature.size else 0.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("outputs", type=Path, nargs="+")
    args = parser.parse_args()
    header = ["output", "AV windows", "reference within 1 m", "no reference", "routes"]
    header += ["duplicates", "on a longer route", "future leaves the lanes"]
    header += ["max abs curvature (1/m)"]
    print("| " + " | ".join(header) + " |")
    print("|---|" + "---:|" * (len(header) - 1))
    for out in args.outputs:
        m = measure(out)
        print(
            f"| {out} | {m['windows']} | {100 * m['within_1m']:.1f} % | "
            f"{100 * m['no_reference']:.1f} % | {m['routes']} | {m['duplicates']} | "
            f"{m['contained']} | {m['leaves_lane']} | {m['max_abs_curvature']:.3f} |"
        )


if __name__ == "__main__":
    main()
