"""Cutting windows out of a scenario: a pure function from a Scenario to arrays.

A window's current step ``t`` runs from ``T_h - 1`` in steps of ``stride`` while
``t + T_f`` stays inside the scenario; history is steps ``t - T_h + 1 .. t`` (the current
step included), future ``t + 1 .. t + T_f``. Windows come from the whole track, not from
``current_time_index`` (``training_20s`` has it at 0). Slot 0 is the AV (``sdc_index``);
slots ``1..N`` are the nearest other agents valid at ``t`` (kept types, within the maximum
distance), nearest first, ties by track index; unused slots are padding (id -1, invalid).
A window whose AV is not valid at ``t`` is skipped and counted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from womd_tools.behaviour.observation import nearest_agents
from womd_tools.configs import check_ranges, typed, within
from womd_tools.errors import ConfigError
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import Scenario
from womd_tools.windows.plausibility import step_flags, window_flags

STATE_CHANNELS = ("x", "y", "heading", "vx", "vy")


@dataclass(frozen=True, slots=True)
class WindowConfig:
    # Step counts up to a 20 s WOMD scene's 199; slots up to WOMD's 128 tracks (AV + 127).
    history_steps: int = within(1, 199, default=20)
    future_steps: int = within(1, 199, default=50)
    stride: int = within(1, 199, default=10)
    num_agents: int = within(1, 127, default=10)
    agent_types: tuple[ObjectType, ...] = (
        ObjectType.VEHICLE,
        ObjectType.PEDESTRIAN,
        ObjectType.CYCLIST,
    )
    max_distance_m: float = within(0, 1000, default=100.0, low_open=True)
    drop_implausible: bool = False  # leave agents breaking physical bounds out of the slots

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def num_slots(self) -> int:
        return 1 + self.num_agents

    def current_steps(self, num_steps: int) -> np.ndarray:
        """Current steps ``t`` of every window a scenario of ``num_steps`` steps holds."""
        return np.arange(self.history_steps - 1, num_steps - self.future_steps, self.stride)

    def record(self) -> dict[str, Any]:
        """The settings as the ``windows:`` group writes them (agent types by name)."""
        names = [ObjectType(t).name.lower() for t in self.agent_types]
        return asdict(self) | {"agent_types": names}

    @classmethod
    def of(cls, raw: dict[str, Any], where: str = "windows") -> WindowConfig:
        """From a ``windows:`` group (or a :meth:`record`), every setting checked."""
        try:
            types = tuple(ObjectType[str(t).upper()] for t in raw.get("agent_types", ()))
        except KeyError as err:
            raise ConfigError(f"{where}.agent_types: unknown type {err}") from err
        return typed(cls, raw, where, **({"agent_types": types} if "agent_types" in raw else {}))


@dataclass(frozen=True, slots=True)
class Windows:
    """``W`` windows of one scenario; ``S = 1 + N`` agent slots, slot 0 the AV.

    Positions are global (float64); the AV pose at ``t`` is the frame origin later stages use.
    """

    window_index: np.ndarray  # (W,) int16, position of the window among all of the scenario
    current_step: np.ndarray  # (W,) int16, t
    track_index: np.ndarray  # (W, S) int32 index into scenario tracks, -1 for padding
    ids: np.ndarray  # (W, S) int64, -1 for padding
    types: np.ndarray  # (W, S) int8 ObjectType
    slot_valid: np.ndarray  # (W, S) bool, a real agent in the slot
    size: np.ndarray  # (W, S, 3) float32 length, width, height at t
    history: dict[str, np.ndarray]  # channel -> (W, S, T_h); float64 x, y; float32 others
    history_valid: np.ndarray  # (W, S, T_h) bool
    future: dict[str, np.ndarray]  # channel -> (W, S, T_f)
    future_valid: np.ndarray  # (W, S, T_f) bool
    av_pose: np.ndarray  # (W, 3) float64 x, y, heading of the AV at t
    av_mean_speed_mps: np.ndarray  # (W,) float32 over the valid future steps
    implausible: np.ndarray  # (W, S) int8 plausibility.Implausible bits over the window
    skipped_av_invalid: int  # windows dropped because the AV is not valid at t

    @property
    def num_windows(self) -> int:
        return int(self.current_step.shape[0])


def _select_agents(
    scenario: Scenario, steps: np.ndarray, cfg: WindowConfig, implausible: np.ndarray
) -> np.ndarray:
    """``(W, S)`` track indices: the AV, then the nearest kept agents valid at each ``t``
    (without the implausible ones, ``(W, A)`` flags, if ``drop_implausible``)."""
    tracks = scenario.tracks
    sdc = scenario.sdc_index
    x, y = tracks.x[:, steps].T, tracks.y[:, steps].T  # (W, A)
    distance = np.hypot(x - x[:, sdc : sdc + 1], y - y[:, sdc : sdc + 1])
    kept_type = np.isin(tracks.types, np.asarray(cfg.agent_types, dtype=np.int8))
    eligible = tracks.valid[:, steps].T & kept_type[None, :] & (distance <= cfg.max_distance_m)
    eligible[:, sdc] = False
    if cfg.drop_implausible:
        eligible &= implausible == 0
    neighbours = nearest_agents(distance, eligible, cfg.num_agents)  # (W, N)
    av = np.full((steps.shape[0], 1), sdc)
    return np.concatenate([av, neighbours], axis=1).astype(np.int32)


def _gather(values: np.ndarray, index: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``values[index, steps]`` for ``(W, S)`` track indices and ``(W, T)`` steps; 0 at pads."""
    safe = np.maximum(index, 0)
    out: np.ndarray = values[safe[:, :, None], steps[:, None, :]]
    out[index < 0] = 0
    return out


def windows_from_scenario(
    scenario: Scenario, cfg: WindowConfig, at: Sequence[int] | None = None
) -> Windows:
    """All windows of one scenario (see the module docstring for the rules), or only those
    whose current steps are ``at`` (any steps with a whole history and future in the
    scenario, on the grid or not; ``window_index`` is then their position in ``at``)."""
    tracks = scenario.tracks
    if at is None:
        all_steps = cfg.current_steps(scenario.num_steps)
    else:
        all_steps = np.asarray(at, dtype=np.int64).reshape(-1)
        last = scenario.num_steps - cfg.future_steps - 1
        if np.any(all_steps < cfg.history_steps - 1) or np.any(all_steps > last):
            raise ValueError(
                f"{scenario.scenario_id}: window steps {all_steps.tolist()} outside "
                f"[{cfg.history_steps - 1}, {last}] (a whole history and future)"
            )
    av_valid = tracks.valid[scenario.sdc_index, all_steps]
    window_index = np.flatnonzero(av_valid).astype(np.int16)  # position among all_steps
    steps = all_steps[av_valid]
    flags = window_flags(
        step_flags(tracks), steps - cfg.history_steps + 1, steps + cfg.future_steps
    )  # (W, A)
    index = _select_agents(scenario, steps, cfg, flags)
    history_steps = steps[:, None] + np.arange(1 - cfg.history_steps, 1)  # (W, T_h)
    future_steps = steps[:, None] + np.arange(1, cfg.future_steps + 1)  # (W, T_f)
    padding = index < 0
    safe = np.maximum(index, 0)
    now = steps[:, None]
    size = np.stack([tracks.length, tracks.width, tracks.height], axis=-1)[safe, now]
    size[padding] = 0
    future = {c: _gather(getattr(tracks, c), index, future_steps) for c in STATE_CHANNELS}
    future_valid = _gather(tracks.valid, index, future_steps)
    av_speed = np.hypot(future["vx"][:, 0], future["vy"][:, 0])  # (W, T_f)
    av_valid_future = future_valid[:, 0]
    counts = av_valid_future.sum(axis=1)
    mean_speed = np.where(
        counts > 0, (av_speed * av_valid_future).sum(axis=1) / np.maximum(counts, 1), np.nan
    )
    sdc = scenario.sdc_index
    return Windows(
        window_index=window_index,
        current_step=steps.astype(np.int16),
        track_index=index,
        ids=np.where(padding, -1, tracks.ids[safe]),
        types=np.where(padding, 0, tracks.types[safe]).astype(np.int8),
        slot_valid=~padding,
        size=size.astype(np.float32),
        history={c: _gather(getattr(tracks, c), index, history_steps) for c in STATE_CHANNELS},
        history_valid=_gather(tracks.valid, index, history_steps),
        future=future,
        future_valid=future_valid,
        av_pose=np.stack(
            [tracks.x[sdc, steps], tracks.y[sdc, steps], tracks.heading[sdc, steps]], axis=1
        ).astype(np.float64),
        av_mean_speed_mps=mean_speed.astype(np.float32),
        implausible=np.where(padding, 0, np.take_along_axis(flags, safe, axis=1)).astype(np.int8),
        skipped_av_invalid=int(np.count_nonzero(~av_valid)),
    )
