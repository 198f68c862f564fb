"""Plausibility flags: a track that speeds, teleports or accelerates beyond its type's
bounds is flagged in the windows that hold the offending steps, and only there; with
``drop_implausible`` it leaves the slots."""

from __future__ import annotations

import dataclasses

import numpy as np

from womd_tools.scenario import scenario_from_bytes
from womd_tools.windows import WindowConfig, windows_from_scenario
from womd_tools.windows.plausibility import Implausible, step_flags, window_flags


def _edited(scenario, track, **arrays):
    tracks = scenario.tracks
    changed = {}
    for name, edit in arrays.items():
        values = getattr(tracks, name).copy()
        edit(values[track])
        changed[name] = values
    return dataclasses.replace(scenario, tracks=dataclasses.replace(tracks, **changed))


def _moving_vehicle(scenario):
    t = scenario.tracks
    vehicles = np.flatnonzero((t.types == 1) & t.valid.all(axis=1))
    vehicles = vehicles[vehicles != scenario.sdc_index]
    return int(vehicles[0])


def test_the_real_sample_has_no_implausible_agent(scenario_bytes):
    scenario = scenario_from_bytes(scenario_bytes)
    assert not step_flags(scenario.tracks).any()


def test_a_teleport_and_overspeed_are_flagged_where_they_happen(scenario_bytes):
    scenario = scenario_from_bytes(scenario_bytes)
    k = _moving_vehicle(scenario)

    def jump(x):
        x[60:] += 40.0  # 40 m in 0.1 s: 400 m/s

    def race(vx):
        vx[80] = 70.0

    edited = _edited(scenario, k, x=jump, vx=race)
    flags = step_flags(edited.tracks)
    assert flags[k, 60] & Implausible.JUMP
    assert flags[k, 80] & Implausible.SPEED
    assert flags[k, 80] & Implausible.ACCELERATION or flags[k, 90] & Implausible.ACCELERATION
    others = np.delete(flags, k, axis=0)
    assert not others.any()
    # Windows over steps 0..69, 10..79, 20..89: the jump at 60 is in all three.
    per_window = window_flags(flags, np.array([0, 10, 20]), np.array([69, 79, 89]))
    assert (per_window[:, k] & Implausible.JUMP).all()
    assert [bool(f & Implausible.SPEED) for f in per_window[:, k]] == [False, False, True]


def test_flagged_agents_are_kept_unless_dropping_is_asked_for(scenario_bytes):
    scenario = scenario_from_bytes(scenario_bytes)
    k = _moving_vehicle(scenario)

    def jump(x):
        x[30:] += 40.0

    edited = _edited(scenario, k, x=jump)
    track_id = int(edited.tracks.ids[k])
    kept = windows_from_scenario(edited, WindowConfig())
    where = kept.ids == track_id
    assert where.any()
    assert (kept.implausible[where] & Implausible.JUMP).all()
    dropped = windows_from_scenario(edited, WindowConfig(drop_implausible=True))
    assert not (dropped.ids == track_id).any()
    assert not dropped.implausible.any()
