"""WOMD enums mirrored as ``IntEnum`` (values as in ``scenario.proto`` / ``map.proto``)."""

from __future__ import annotations

from enum import IntEnum


class ObjectType(IntEnum):
    UNSET = 0
    VEHICLE = 1
    PEDESTRIAN = 2
    CYCLIST = 3
    OTHER = 4


class LaneType(IntEnum):
    UNDEFINED = 0
    FREEWAY = 1
    SURFACE_STREET = 2
    BIKE_LANE = 3


class RoadLineType(IntEnum):
    UNKNOWN = 0
    BROKEN_SINGLE_WHITE = 1
    SOLID_SINGLE_WHITE = 2
    SOLID_DOUBLE_WHITE = 3
    BROKEN_SINGLE_YELLOW = 4
    BROKEN_DOUBLE_YELLOW = 5
    SOLID_SINGLE_YELLOW = 6
    SOLID_DOUBLE_YELLOW = 7
    PASSING_DOUBLE_YELLOW = 8


class RoadEdgeType(IntEnum):
    UNKNOWN = 0
    BOUNDARY = 1
    MEDIAN = 2


class SignalState(IntEnum):
    """Traffic signal state of one lane (``TrafficSignalLaneState.State``)."""

    UNKNOWN = 0
    ARROW_STOP = 1
    ARROW_CAUTION = 2
    ARROW_GO = 3
    STOP = 4
    CAUTION = 5
    GO = 6
    FLASHING_STOP = 7
    FLASHING_CAUTION = 8


class MapFeatureKind(IntEnum):
    """The ``feature_data`` oneof of ``MapFeature``; values are ours, not field numbers."""

    LANE = 0
    ROAD_LINE = 1
    ROAD_EDGE = 2
    STOP_SIGN = 3
    CROSSWALK = 4
    SPEED_BUMP = 5
    DRIVEWAY = 6


class NeighborField(IntEnum):
    """Columns of a lane's ``left_neighbors`` / ``right_neighbors`` rows."""

    FEATURE_ID = 0
    SELF_START = 1
    SELF_END = 2
    NEIGHBOR_START = 3
    NEIGHBOR_END = 4


class BoundaryField(IntEnum):
    """Columns of a lane's ``left_boundaries`` / ``right_boundaries`` rows."""

    LANE_START = 0
    LANE_END = 1
    FEATURE_ID = 2
    TYPE = 3  # a RoadLineType


class PointField(IntEnum):
    X = 0
    Y = 1
    Z = 2


MPH_TO_MPS = 0.44704
