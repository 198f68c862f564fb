"""The typed scenario: frozen dataclasses of read-only numpy arrays.

Shapes use ``A`` tracks, ``T`` steps, ``F`` features of one kind, ``P`` points and ``L``
signal-controlled lanes. Variable-length lists (polylines, lane links) are :class:`Ragged`:
one flat value array plus offsets, so a whole map is a handful of arrays, not objects.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, fields

import numpy as np

from womd_tools.scenario.enums import ObjectType


def offsets_of(counts: np.ndarray) -> np.ndarray:
    """``(F + 1,)`` int64 offsets of lists of ``counts`` ``(F,)`` items laid end to end."""
    offsets = np.zeros(counts.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    return offsets


def range_indices(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The flat indices of the ranges ``[starts[i], starts[i] + counts[i])`` (``counts``
    non-negative), range after range: a ragged gather in one indexing."""
    indices: np.ndarray = np.repeat(starts - (np.cumsum(counts) - counts), counts) + np.arange(
        counts.sum()
    )
    return indices


def _freeze(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False


@dataclass(frozen=True, slots=True)
class Ragged:
    """A list of variable-length arrays stored flat.

    Attributes:
        values: ``(P, ...)`` all rows, list after list.
        offsets: ``(F + 1,)`` int64; list ``i`` is ``values[offsets[i]:offsets[i + 1]]``.
    """

    values: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        if self.offsets.ndim != 1 or self.offsets.shape[0] < 1 or self.offsets[0] != 0:
            raise ValueError("offsets must be 1-D and start at 0")
        if self.offsets[-1] != self.values.shape[0] or np.any(np.diff(self.offsets) < 0):
            raise ValueError("offsets must be non-decreasing and end at len(values)")
        _freeze(self)

    @classmethod
    def from_counts(cls, values: np.ndarray, counts: np.ndarray) -> Ragged:
        """``values`` cut into consecutive lists of ``counts`` rows."""
        return cls(values=values, offsets=offsets_of(counts))

    @classmethod
    def from_lists(cls, lists: list[np.ndarray], row_shape: tuple[int, ...], dtype: type) -> Ragged:
        lengths = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        offsets = offsets_of(lengths)
        if lists and offsets[-1]:
            values = np.concatenate(
                [np.asarray(x, dtype=dtype).reshape(-1, *row_shape) for x in lists]
            )
        else:
            values = np.zeros((0, *row_shape), dtype=dtype)
        return cls(values=values, offsets=offsets)

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def __getitem__(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(len(self)):
            yield self[i]


@dataclass(frozen=True, slots=True)
class Tracks:
    """Object tracks, one row per track, one column per step. Invalid steps hold zeros.

    Positions are float64 (global coordinates are thousands of metres); the rest float32.
    """

    ids: np.ndarray  # (A,) int64
    types: np.ndarray  # (A,) int8 ObjectType
    x: np.ndarray  # (A, T) float64 metres
    y: np.ndarray  # (A, T) float64
    z: np.ndarray  # (A, T) float64
    length: np.ndarray  # (A, T) float32 metres
    width: np.ndarray  # (A, T) float32
    height: np.ndarray  # (A, T) float32
    heading: np.ndarray  # (A, T) float32 radians
    vx: np.ndarray  # (A, T) float32 m/s
    vy: np.ndarray  # (A, T) float32
    valid: np.ndarray  # (A, T) bool

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def num_tracks(self) -> int:
        return int(self.ids.shape[0])

    @property
    def num_steps(self) -> int:
        return int(self.valid.shape[1])

    def count_by_type(self) -> dict[str, int]:
        counts = np.bincount(self.types.astype(np.int64), minlength=len(ObjectType))
        return {t.name.lower(): int(counts[t]) for t in ObjectType}


@dataclass(frozen=True, slots=True)
class Lanes:
    """Lane centres and the lane graph. Links (entry/exit/neighbours) are feature ids."""

    ids: np.ndarray  # (F,) int64
    types: np.ndarray  # (F,) int8 LaneType
    speed_limit_mps: np.ndarray  # (F,) float32, converted from the proto's mph
    interpolating: np.ndarray  # (F,) bool
    polylines: Ragged  # (P, 3) float64 x, y, z
    entry_lanes: Ragged  # (E,) int64
    exit_lanes: Ragged  # (E,) int64
    left_neighbors: Ragged  # (N, 5) int64, columns NeighborField
    right_neighbors: Ragged  # (N, 5) int64
    left_boundaries: Ragged  # (B, 4) int64, columns BoundaryField
    right_boundaries: Ragged  # (B, 4) int64

    def __post_init__(self) -> None:
        _freeze(self)


@dataclass(frozen=True, slots=True)
class Polylines:
    """Road lines, road edges or polygons (crosswalks, speed bumps, driveways)."""

    ids: np.ndarray  # (F,) int64
    types: np.ndarray  # (F,) int8 RoadLineType / RoadEdgeType; 0 for polygons
    points: Ragged  # (P, 3) float64

    def __post_init__(self) -> None:
        _freeze(self)


@dataclass(frozen=True, slots=True)
class StopSigns:
    ids: np.ndarray  # (F,) int64
    positions: np.ndarray  # (F, 3) float64
    lanes: Ragged  # (·,) int64 ids of the lanes each sign controls

    def __post_init__(self) -> None:
        _freeze(self)


@dataclass(frozen=True, slots=True)
class MapFeatures:
    lanes: Lanes
    road_lines: Polylines
    road_edges: Polylines
    stop_signs: StopSigns
    crosswalks: Polylines
    speed_bumps: Polylines
    driveways: Polylines
    num_unknown: int = 0  # features of a kind this code does not know, skipped

    def count_by_kind(self) -> dict[str, int]:
        return {
            "lane": len(self.lanes.ids),
            "road_line": len(self.road_lines.ids),
            "road_edge": len(self.road_edges.ids),
            "stop_sign": len(self.stop_signs.ids),
            "crosswalk": len(self.crosswalks.ids),
            "speed_bump": len(self.speed_bumps.ids),
            "driveway": len(self.driveways.ids),
            "unknown": self.num_unknown,
        }


@dataclass(frozen=True, slots=True)
class SignalStates:
    """Dynamic map states on a fixed set of lanes (the union over all steps, sorted by id).

    A lane that has no state at some step reads ``UNKNOWN`` there and ``observed`` False.
    """

    lane_ids: np.ndarray  # (L,) int64
    states: np.ndarray  # (T, L) int8 SignalState
    stop_points: np.ndarray  # (L, 3) float64, the first one reported for the lane
    observed: np.ndarray  # (T, L) bool

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def num_frames(self) -> int:
        """Steps with at least one lane state."""
        return int(self.observed.any(axis=1).sum())


@dataclass(frozen=True, slots=True)
class Scenario:
    """One WOMD scenario as arrays; built and validated by the factories in ``decode``."""

    scenario_id: str
    timestamps_s: np.ndarray  # (T,) float64
    current_index: int
    sdc_index: int
    tracks: Tracks
    map: MapFeatures
    signals: SignalStates
    tracks_to_predict: np.ndarray  # (K,) int64 track indices
    prediction_difficulty: np.ndarray  # (K,) int8
    objects_of_interest: np.ndarray  # (·,) int64 track ids
    extras: dict[str, str] = field(default_factory=dict)  # provenance, e.g. layout

    def __post_init__(self) -> None:
        _freeze(self)

    @property
    def num_steps(self) -> int:
        return int(self.timestamps_s.shape[0])
