"""The synthetic world: genuine protos, a consistent lane graph, plausible and reactive
traffic, determinism, and the prep pipeline on top of it."""

from __future__ import annotations

import itertools
import json

import numpy as np
import polars as pl
import pytest

from womd_tools.behaviour.features import feature_names
from womd_tools.cli.main import main
from womd_tools.io import TFRecordReader
from womd_tools.scenario.enums import ObjectType, SignalState
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.scenario.reader import read_scenarios
from womd_tools.synth.files import FORMAT_VERSION, scenario_id
from womd_tools.synth.roads import LAYOUTS, build_road
from womd_tools.synth.world import WorldConfig, reaction_to_av, simulate
from womd_tools.tables.content import read_table

SHORT, LONG = 4, 2  # 9.1 s scenarios (one per layout) and 20 s ones


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    for name, count, duration in (("short", SHORT, 9.1), ("long", LONG, 20.0)):
        args = [f"out={root / name}", f"num_scenarios={count}", f"duration_s={duration}"]
        assert main(["synth", *args, "seed=5", "scenarios_per_shard=2", "progress=false"]) == 0
    return root


def _records(folder):
    for path in sorted(folder.glob("synthetic.tfrecord-*")):
        yield from read_scenarios(path)


def test_shards_parse_with_the_official_protos_and_our_reader(worlds):
    pb = scenario_pb2()
    for name, count, steps, current in (("short", SHORT, 91, 10), ("long", LONG, 199, 0)):
        folder = worlds / name
        raw = [
            r.data for p in sorted(folder.glob("synthetic.tfrecord-*")) for r in TFRecordReader(p)
        ]
        assert len(raw) == count
        official = [pb.Scenario.FromString(data) for data in raw]
        ours = [r.scenario for r in _records(folder)]
        assert all(s is not None for s in ours)
        for message, scenario in zip(official, ours, strict=True):
            assert message.scenario_id == scenario.scenario_id
            assert len(message.timestamps_seconds) == scenario.num_steps == steps
            assert message.current_time_index == scenario.current_index == current
            assert len(message.tracks) == scenario.tracks.num_tracks
            assert scenario.tracks.valid[scenario.sdc_index].all()
            predicted = len(scenario.tracks_to_predict)
            assert (predicted > 0) if current == 10 else (predicted == 0)
            kinds = {int(t) for t in scenario.tracks.types}
            assert ObjectType.VEHICLE in kinds
    all_kinds = {int(t) for r in _records(worlds / "short") for t in r.scenario.tracks.types}
    assert {ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST} <= all_kinds


def test_world_json_records_settings_seed_and_planted_weights(worlds):
    world = json.loads((worlds / "short" / "world.json").read_text())
    assert world["format_version"] == FORMAT_VERSION
    assert world["settings"]["seed"] == 5
    assert world["planted_weights"] == WorldConfig().weights
    assert [s["scenarios"] for s in world["shards"]] == [2, 2]
    decisions = pl.read_parquet(worlds / "short" / "av_decisions.parquet")
    # A start at 0, the first window's current step 19, then every 5 s or sooner after a
    # safety check: always on the windows' steps (19 + 10 k) and never more than 5 s apart.
    by_scenario = decisions.group_by("scenario_id").agg(pl.col("step").sort())
    assert by_scenario.height == SHORT
    for steps in by_scenario.get_column("step").to_list():
        assert steps[:2] == [0, 19]
        assert all((t - 19) % 10 == 0 for t in steps[1:]), steps
        assert all(0 < b - a <= 50 for a, b in itertools.pairwise(steps[1:])), steps
        assert 90 - steps[-1] <= 50, steps  # 91 steps: no stretch without a decision
    assert decisions.get_column("probability").is_between(0, 1).all()


def test_same_settings_and_seed_give_the_same_bytes(worlds, tmp_path):
    args = ["num_scenarios=2", "duration_s=9.1", "seed=5", "scenarios_per_shard=2"]
    assert main(["synth", f"out={tmp_path}", *args, "progress=false"]) == 0
    first = (worlds / "short" / "synthetic.tfrecord-00000-of-00002").read_bytes()
    assert (tmp_path / "synthetic.tfrecord-00000-of-00001").read_bytes() == first
    # A rerun with the same settings does nothing; other settings are refused.
    assert main(["synth", f"out={tmp_path}", *args, "progress=false"]) == 0
    assert main(["synth", f"out={tmp_path}", *args[:-1], "seed=6", "progress=false"]) == 1
    # A world of an older format with the same settings is made again.
    world_file = tmp_path / "world.json"
    old = json.loads(world_file.read_text()) | {"format_version": FORMAT_VERSION - 1}
    world_file.write_text(json.dumps(old))
    assert main(["synth", f"out={tmp_path}", *args, "progress=false"]) == 0
    assert json.loads(world_file.read_text())["format_version"] == FORMAT_VERSION
    assert (tmp_path / "synthetic.tfrecord-00000-of-00001").read_bytes() == first


@pytest.mark.parametrize("layout", LAYOUTS)
def test_lane_graph_is_consistent(layout):
    road = build_road(layout)
    lanes = road.lanes
    features = set(lanes) | {i for i, _, _ in road.lines} | {i for i, _, _ in road.edges}
    for lane in lanes.values():
        assert set(lane.entries) | set(lane.exits) <= set(lanes)
        for exit_id in lane.exits:
            # Polylines are continuous: an exit starts where its lane ends.
            assert np.linalg.norm(lanes[exit_id].points[0] - lane.points[-1]) < 0.05
            assert lane.id in lanes[exit_id].entries
        steps = np.linalg.norm(np.diff(lane.points, axis=0), axis=1)
        assert steps.max() < 0.6, f"lane {lane.id}: gap {steps.max():.2f} m"
        for neighbour in (lane.left, lane.right):
            if neighbour is not None:
                # Index ranges cover both lanes: parallel lanes have equal point counts.
                assert len(lanes[neighbour].points) == len(lane.points)
        for boundary in (lane.left_boundary, lane.right_boundary):
            if boundary is not None:
                assert boundary[0] in features
        assert lane.speed_limit_mph > 0
    for route in road.routes:
        assert all(b in lanes[a].exits for a, b in itertools.pairwise(route))


def test_signals_change_over_time_and_stop_at_the_lane_end(worlds):
    (scenario,) = [
        r.scenario for r in _records(worlds / "short") if r.scenario.signals.lane_ids.size
    ][:1]
    signals = scenario.signals
    states = signals.states[signals.observed]
    assert {SignalState.GO, SignalState.STOP} <= {int(s) for s in np.unique(states)}
    lanes = scenario.map.lanes
    for j, lane_id in enumerate(signals.lane_ids.tolist()):
        end = lanes.polylines[int(np.flatnonzero(lanes.ids == lane_id)[0])][-1, :2]
        np.testing.assert_allclose(signals.stop_points[j, :2], end, atol=1e-3)


def _box_overlaps(tracks, t: int, margin: float = 0.3) -> list[tuple[int, int]]:
    """Vehicle pairs whose three-circle body approximations overlap by more than margin."""
    found = []
    movers = np.flatnonzero((tracks.types != ObjectType.PEDESTRIAN) & tracks.valid[:, t])
    centres, radius = {}, {}
    for i in movers.tolist():
        length, width, h = tracks.length[i, t], tracks.width[i, t], tracks.heading[i, t]
        offsets = np.array([-1.0, 0.0, 1.0]) * (length - width) / 2
        direction = np.array([np.cos(h), np.sin(h)])
        centres[i] = np.array([tracks.x[i, t], tracks.y[i, t]]) + offsets[:, None] * direction
        radius[i] = width / 2
    for a in movers.tolist():
        for b in movers.tolist():
            if b <= a:
                continue
            d = np.linalg.norm(centres[a][:, None] - centres[b][None], axis=-1)
            if (d < radius[a] + radius[b] - margin).any():
                found.append((a, b))
    return found


def _unavoidable(decisions: pl.DataFrame, scenario_id: str, step: int) -> bool:
    """Whether every proposal of the AV's decision governing ``step`` was, by its own
    features, in collision (a cut-in too close to escape)."""
    governing = decisions.filter(
        (pl.col("scenario_id") == scenario_id) & (pl.col("step") <= step)
    ).sort("step")[-1]
    features = np.asarray(governing.get_column("features")[0].to_list())
    valid = np.asarray(governing.get_column("valid")[0].to_list())
    return bool(features[valid, feature_names().index("safety")].min() > 0)


def test_traffic_is_physically_plausible(worlds):
    decisions = pl.read_parquet(worlds / "long" / "av_decisions.parquet")
    for record in _records(worlds / "long"):
        tracks = record.scenario.tracks
        movers = tracks.types != ObjectType.PEDESTRIAN
        speed = np.hypot(tracks.vx, tracks.vy)
        ok = tracks.valid & movers[:, None]
        assert speed[ok].max() < 25.0  # 40-45 mph roads, drivers at up to 110 % of the limit
        accel = np.diff(speed, axis=1) / 0.1
        pair = ok[:, 1:] & ok[:, :-1]
        assert np.abs(accel[pair]).max() <= 9.0 + 1e-3
        jerk = np.diff(accel, axis=1) / 0.1
        assert np.percentile(np.abs(jerk[pair[:, 1:] & pair[:, :-1]]), 95) < 10.0
        walking = np.hypot(tracks.vx, tracks.vy)[tracks.valid & ~movers[:, None]]
        assert walking.size == 0 or walking.max() < 2.5
        sid = record.scenario.scenario_id
        overlaps = [
            (t, p)
            for t in range(0, record.scenario.num_steps, 5)
            for p in _box_overlaps(tracks, t)
            # The AV in a collision it could not avoid (every proposal collides) is an
            # outcome of the traffic, not of the AV; any other overlap is a defect.
            if not (0 in p and _unavoidable(decisions, sid, t))
        ]
        assert overlaps == [], f"{sid}: vehicles overlap (step, pair) {overlaps[:3]}"


@pytest.mark.parametrize(("layout", "at_step"), [("straight", 19), ("merge", 19)])
def test_traffic_reacts_to_the_av(layout, at_step, capsys):
    """Re-simulate one scene under two AV choices (keep the limit vs stop): followers and
    merging vehicles end up elsewhere, by a reported amount."""
    cfg = WorldConfig()
    index = LAYOUTS.index(layout)
    moved = reaction_to_av(3, index, layout, cfg, at_step)
    with capsys.disabled():
        print(
            f"\n{layout}: {int((moved > 0.5).sum())} of {moved.size} agents moved > 0.5 m "
            f"(max {moved.max():.1f} m) when the AV stops instead of keeping the limit"
        )
    assert moved.max() > 3.0
    assert (moved > 0.5).sum() >= 2


def test_planted_cost_steers_the_av():
    """With no noise the AV always takes the cheapest proposal; with noise it does not."""
    greedy = simulate(0, "g", "straight", 1, WorldConfig(duration_s=9.1, temperature=0.0))
    noisy = simulate(0, "n", "straight", 1, WorldConfig(duration_s=9.1, temperature=5.0))
    weights = WorldConfig().weight_vector
    for decision in greedy.decisions:
        cost = np.asarray(decision["features"]) @ weights
        cost[~np.asarray(decision["valid"])] = np.inf
        assert decision["choice"] == int(np.argmin(cost))
    assert any(d["probability"] < 0.5 for d in noisy.decisions)


def test_prep_on_the_world_and_lane_change_flags_agree_with_the_generator(worlds, tmp_path):
    out = tmp_path / "prep"
    args = [f"input={worlds / 'short'}", f"out={out}", "progress=false"]
    cards = [f"card.dir={tmp_path / 'cards'}", "card.dataset=synth"]
    assert main(["stage=windows", "+stages=[windows,maps,cache,card]", *args, *cards]) == 0
    maps = pl.from_arrow(read_table(out, "maps"))
    windows = pl.from_arrow(read_table(out, "windows"))
    assert maps.height == windows.height == SHORT * 3
    # Scenario i of the world uses layouts[i % 4].
    layout_of = {scenario_id(5, i): LAYOUTS[i % len(LAYOUTS)] for i in range(SHORT)}
    roads = {layout: build_road(layout) for layout in LAYOUTS}
    checked = 0
    for row in maps.iter_rows(named=True):
        ref = row["av_reference_route"]
        assert ref >= 0, "the AV always drives on a lane of the synthetic road"
        ids = np.asarray(row["route_lane_id"][0][ref])
        valid = np.asarray(row["route_valid"][0][ref])
        lanes = roads[layout_of[row["scenario_id"]]].lanes
        assert set(ids[valid].tolist()) <= set(lanes)
        # The generator's lane graph: may the AV leave the lane at its point (the route's
        # first waypoint) for a neighbour? (Neighbour ranges are whole synthetic lanes.)
        here = lanes[int(ids[0])]
        assert row["can_change_left"] == (here.lane_change and here.left is not None)
        assert row["can_change_right"] == (here.lane_change and here.right is not None)
        checked += 1
    assert checked == SHORT * 3
    card = (tmp_path / "cards" / "synth.md").read_text()
    assert "## Filter funnel" in card
    assert "## Tensor cache layout" in card


def test_drivers_differ_from_their_own_stream_and_a_slow_leader_blocks_the_avs_lane():
    """Differing drivers change who yields (and the closers' speeds), not where anybody
    starts; a slow leader is a
    heavy vehicle 20-40 m ahead of the AV on its route that keeps its lane."""
    from womd_tools.synth.config import Rules
    from womd_tools.synth.scene import Scene

    alike = Scene(np.random.default_rng([4, 0]), "straight", WorldConfig())
    rules = Rules(driver_spread=0.5, closing_share=0.5)
    differ = Scene(np.random.default_rng([4, 0]), "straight", WorldConfig(rules=rules))
    for name in ("active", "route", "s"):
        assert np.array_equal(getattr(alike.state, name), getattr(differ.state, name))
    assert np.array_equal(alike.drivers.length, differ.drivers.length)
    assert np.ptp(alike.drivers.gap_s) == 0 < np.ptp(differ.drivers.gap_s)
    closers = ~differ.drivers.lets_in
    assert closers.any()
    assert not closers[0]  # never the AV
    assert (differ.drivers.politeness[closers] == 0).all()
    assert (differ.drivers.headway_s[closers] <= 1.0).all()

    for seed in range(5):
        cfg = WorldConfig(slow_leader_share=1.0)
        scene = Scene(np.random.default_rng([seed, 0]), "straight", cfg)
        route, s = scene.state.route[0], scene.state.s[0]
        assert route[1] == route[0]
        assert 20.0 <= s[1] - s[0] <= 40.0
        assert scene.drivers.speed_factor[1] <= 0.45
        assert scene.drivers.length[1] >= 9.0
        assert not scene.drivers.can_change[1]
