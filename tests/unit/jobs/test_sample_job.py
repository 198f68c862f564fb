"""The whole prep chain on the real samples: windows -> maps -> cache -> card, and render."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
import torch

from cpbp.data.cache import CacheError, CacheSplit, cache_dir
from womd_tools.cache.layout import ROUTE_CHANNELS
from womd_tools.cli.main import main
from womd_tools.tables.content import read_table


@pytest.fixture(scope="module")
def sample_out(tmp_path_factory, scenario_path, example_path):
    out = tmp_path_factory.mktemp("sample")
    rc = main(
        [
            "job=sample",
            f"input=[{scenario_path},{example_path}]",
            f"out={out}",
            f"card.dir={out}/cards",
            "progress=false",
        ]
    )
    assert rc == 0
    return out


def _frame(x, y, pose):
    """Global -> AV frame, written out independently of womd_tools.cache.build."""
    shape = (-1,) + (1,) * (x.ndim - 1)
    ox, oy, h = (pose[:, i].reshape(shape) for i in range(3))
    return np.cos(h) * (x - ox) + np.sin(h) * (y - oy), -np.sin(h) * (x - ox) + np.cos(h) * (y - oy)


def _array(frame: pl.DataFrame, name: str) -> np.ndarray:
    values = frame.get_column(name).to_numpy()
    return np.asarray(values.tolist(), dtype=np.float64)


def test_cache_round_trips_to_the_parquet_it_came_from(sample_out):
    windows = pl.from_arrow(read_table(sample_out, "windows")).sort("scenario_id", "window_index")
    maps = pl.from_arrow(read_table(sample_out, "maps")).sort("scenario_id", "window_index")
    split = CacheSplit(cache_dir(sample_out), "test")
    assert len(split) == windows.height == 6
    cached = split.batch(np.arange(len(split)))
    index = pl.DataFrame(split.store.keys(), schema=["scenario_id", "window_index"], orient="row")
    order = index.with_row_index("row").sort("scenario_id", "window_index").get_column("row")
    cached = {k: v.numpy()[order.to_numpy()] for k, v in cached.items()}

    pose = windows.select("av_x", "av_y", "av_heading").to_numpy().astype(np.float64)
    np.testing.assert_array_equal(cached["av_pose"], pose)
    valid = np.asarray(windows.get_column("history_valid").to_list())
    x, y = _frame(_array(windows, "history_x"), _array(windows, "history_y"), pose)
    history = cached["agent_history"]
    np.testing.assert_allclose(history[..., 0][valid], x[valid], atol=1e-3)
    np.testing.assert_allclose(history[..., 1][valid], y[valid], atol=1e-3)
    assert (history[~valid] == 0).all()
    np.testing.assert_array_equal(cached["agent_history_valid"], valid)
    speed = np.hypot(_array(windows, "future_vx")[:, 0], _array(windows, "future_vy")[:, 0])
    future_ok = np.asarray(windows.get_column("future_valid").to_list())[:, 0]
    np.testing.assert_allclose(
        cached["plan_target"][..., 3][future_ok], speed[future_ok], rtol=1e-5
    )

    route_ok = np.asarray(maps.get_column("route_valid").to_list())
    rx, ry = _frame(_array(maps, "route_x"), _array(maps, "route_y"), pose)
    routes = cached["routes"].astype(np.float64)
    # float16 in the cache: within 0.1 m over the +-200 m the routes span.
    np.testing.assert_allclose(routes[..., 0][route_ok], rx[route_ok], atol=0.1)
    np.testing.assert_allclose(routes[..., 1][route_ok], ry[route_ok], atol=0.1)
    limit = ROUTE_CHANNELS.index("speed_limit_mps")
    expected_limit = _array(maps, "route_speed_limit_mps")
    np.testing.assert_allclose(routes[..., limit][route_ok], expected_limit[route_ok], rtol=1e-3)
    lane_change = maps.select("can_change_left", "can_change_right").to_numpy()
    np.testing.assert_array_equal(cached["lane_change"], lane_change)
    np.testing.assert_array_equal(cached["irl_eligible"], maps.get_column("irl_eligible"))


def test_loader_hands_out_tensors_without_copying(sample_out):
    split = CacheSplit(cache_dir(sample_out), "test")
    window = split.window(len(split) - 1)
    shard = split.store.shards[-1]
    assert isinstance(window["routes"], torch.Tensor)
    assert window["routes"].dtype == torch.float16
    last = len(shard["agent_history"]) - 1
    # Agents are views of the mapped files; routes are unpacked (womd_tools/cache/packing.py).
    assert np.shares_memory(window["agent_history"].numpy(), shard["agent_history"])
    np.testing.assert_array_equal(window["agent_history"].numpy(), shard["agent_history"][last])
    batch = split.batch([5, 0, 3])
    for name in ("agent_history", "routes", "av_pose"):
        for row, i in enumerate([5, 0, 3]):
            np.testing.assert_array_equal(batch[name][row].numpy(), split.window(i)[name].numpy())
    with pytest.raises(IndexError):
        split.batch([len(split)])


def test_loader_errors_name_the_folder(tmp_path, sample_out):
    with pytest.raises(CacheError, match="no cache"):
        cache_dir(tmp_path)
    (folder,) = (sample_out / "cache").iterdir()
    victim = next((folder / "split=test").iterdir()) / "route_points.npy"
    saved = victim.read_bytes()
    try:
        np.save(victim, np.zeros((3, 2), np.float16))
        with pytest.raises(CacheError, match=r"route_points\.npy"):
            CacheSplit(folder, "test")
    finally:
        victim.write_bytes(saved)


def test_card_is_complete_and_agrees_with_the_tables(sample_out):
    card = (sample_out / "cards" / "womd_samples.md").read_text()
    for heading in ("## Contents", "## Filter funnel", "## Schemas", "## Tensor cache layout"):
        assert heading in card
    for figure in ("funnel", "av_speed", "agents_by_type", "routes_per_agent", "lane_change"):
        png = sample_out / "cards" / "womd_samples" / f"{figure}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"(womd_samples/{figure}.png)" in card
    maps = pl.from_arrow(read_table(sample_out, "maps"))
    windows = pl.from_arrow(read_table(sample_out, "windows"))
    # The funnel's steps are the filter's, in its order: a reference route, speed, options.
    referenced = maps.filter(pl.col("av_reference_route") >= 0)
    fast = int((referenced.get_column("av_mean_speed_mps") >= 3.0).sum())
    eligible = int(maps.get_column("irl_eligible").sum())
    assert f"| windows in | {windows.height} | 0 |" in card
    dropped = windows.height - referenced.height
    assert f"within the routes' lanes | {referenced.height} | {dropped} |" in card
    assert f"| AV mean speed ≥ 3.0 m/s | {fast} | {referenced.height - fast} |" in card
    assert f"(irl_eligible) | {eligible} | {fast - eligible} |" in card
    assert "| pedestrian | pedestrian |" in card  # why agents have no routes, per type
    same_road = int(maps.select(pl.col("routes_same_road").list.explode().sum()).item())
    assert f"({same_road} candidates dropped in\nthese windows)" in card
    # Schema tables come from the pyarrow schemas: every column of the table is listed.
    for column in set(maps.columns) - {"split"}:  # the hive partition key
        assert f"| `{column}` |" in card
    assert "`routes` | (11, 4, 100, 8) | `float16`" in card


def test_render_draws_a_window_of_the_sample(tmp_path, scenario_path):
    image = tmp_path / "window.png"
    scenario_id = "637f20cafde22ff8"
    assert (
        main(["render", f"input={scenario_path}", f"window={scenario_id}:1", f"out={image}"]) == 0
    )
    assert image.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert image.stat().st_size > 50_000  # a full map, not an empty canvas
    assert main(["render", f"input={scenario_path}", "window=nope:0", f"out={image}"]) != 0


def test_readme_maps_join_query_runs(sample_out):
    """The README's analyst query joining windows and maps, on the sample output."""

    def scan(table):
        return pl.scan_parquet(f"{sample_out}/{table}/**/*.parquet", hive_partitioning=True)

    maps = scan("maps").select(
        "scenario_id", "window_index", "irl_eligible", "lane_change_possible"
    )
    result = (
        scan("windows")
        .join(maps, on=["scenario_id", "window_index"])
        .group_by("split", "lane_change_possible")
        .agg(pl.len().alias("windows"), pl.col("irl_eligible").sum())
        .collect()
    )
    assert result.get_column("windows").sum() == 6


def test_the_window_builder_gives_the_cache_stage_arrays(sample_out, scenario_path, example_path):
    """The builder in memory, with the settings the cache's layout records, on the scenarios
    the job read: the very arrays the cache stage wrote, every window of every split."""
    from womd_tools.cache.window import build_windows
    from womd_tools.scenario.reader import read_scenarios

    folder = cache_dir(sample_out)
    cached = {}
    for split in ("train", "val", "test"):
        store = CacheSplit(folder, split).store
        for i, key in enumerate(store.keys()):
            cached[key] = store.window(i)
    settings = store.layout.settings
    built = {}
    for path in (scenario_path, example_path):
        for record in read_scenarios(str(path)):
            assert record.scenario is not None, record.error
            scenario = record.scenario
            result = build_windows(scenario, settings)
            for row, index in enumerate(result.windows.window_index.tolist()):
                built[(scenario.scenario_id, index)] = {
                    name: array[row] for name, array in result.arrays.items()
                }
    assert built.keys() == cached.keys()
    assert len(built) >= 6
    for key, arrays in cached.items():
        for name, array in arrays.items():
            np.testing.assert_array_equal(built[key][name], array, err_msg=f"{key} {name}")
