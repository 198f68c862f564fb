"""Safety rules, enforced over the source tree and on hostile strings from the data."""

from __future__ import annotations

import re
from pathlib import Path

from tests.shards import write_shards
from womd_tools.cli.main import main
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.tables.content import read_table

REPO = Path(__file__).resolve().parents[2]
SOURCES = [
    p
    for folder in ("womd_tools", "cpbp", "bench", "experiments")
    for p in (REPO / folder).rglob("*.py")
] + [REPO / "train.py"]


def _code(path: Path) -> str:
    return path.read_text()


def test_no_pickle_anywhere_in_data_paths():
    for path in SOURCES:
        text = _code(path)
        assert not re.search(r"^\s*(import pickle|from pickle|import cloudpickle)", text, re.M), (
            path
        )
        assert not re.search(r"allow_pickle\s*=\s*True", text), path
        for call in re.findall(r"np\.load\([^)]*\)", text):
            assert "allow_pickle=False" in call, (path, call)


def test_checkpoints_are_loaded_with_weights_only():
    calls = 0
    for path in SOURCES:
        for call in re.findall(
            r"(?:torch\.load|load_from_checkpoint)\((?:[^()]|\([^()]*\))*\)", _code(path)
        ):
            calls += 1
            assert "weights_only=True" in call, (path, call)
    for call in re.findall(r"\.fit\((?:[^()]|\([^()]*\))*\)", _code(REPO / "cpbp/training/run.py")):
        assert "weights_only=True" in call, call
    assert calls >= 1


def test_a_scenario_id_like_a_path_is_written_safely(tmp_path, scenario_bytes):
    message = scenario_pb2().Scenario.FromString(scenario_bytes)
    message.scenario_id = "../../escaped"
    folder = tmp_path / "deep" / "in"
    write_shards(folder, message.SerializeToString(), 1, 1)
    # write_shards sets its own ids; put the hostile one back into the file it wrote.
    from womd_tools.io import TFRecordWriter

    (shard,) = sorted(folder.iterdir())
    with TFRecordWriter(shard) as writer:
        writer.write(message.SerializeToString())
    out = tmp_path / "deep" / "out"
    stages = "+stages=[windows,maps,cache]"
    assert main(["stage=windows", stages, f"input={folder}", f"out={out}", "progress=false"]) == 0
    windows = read_table(out, "windows")
    assert set(windows.column("scenario_id").to_pylist()) == {"../../escaped"}
    outside = [p for p in tmp_path.rglob("*") if not p.is_relative_to(tmp_path / "deep")]
    assert outside == []
    assert not (tmp_path / "escaped").exists()
    image = out / "window.png"
    assert main(["render", f"input={folder}", "window=../../escaped:0", f"out={image}"]) == 0
    assert image.is_file()
