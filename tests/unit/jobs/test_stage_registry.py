"""The stage registry: stages declared once, found by module, ordered by the data flow."""

from __future__ import annotations

import pytest

from womd_tools.jobs.compose import compose
from womd_tools.jobs.stage import Stage, config_hash, registry


def test_the_stages_are_found_and_ordered_upstream_first():
    stages = registry()
    assert list(stages) == ["windows", "maps", "cache", "card"]
    for position, stage in enumerate(stages.values()):
        assert all(list(stages).index(u) < position for u in stage.upstream)
    assert [s.name for s in stages.values() if s.reads_scenarios] == ["windows", "maps"]


def test_a_stage_is_either_a_scenario_stage_or_a_folder_stage():
    with pytest.raises(ValueError, match="give rows and schema, or run"):
        Stage(name="nothing")
    with pytest.raises(ValueError, match="give rows and schema, or run"):
        Stage(name="rows_without_schema", rows=lambda *args: None)  # type: ignore[arg-type,return-value]


def test_config_hashes_cover_what_each_stage_declares(tmp_path):
    base = compose([f"input={tmp_path}", f"out={tmp_path}"])
    other_maps = compose([f"input={tmp_path}", f"out={tmp_path}", "maps.max_crosswalks=2"])
    assert config_hash(base, "windows") == config_hash(other_maps, "windows")
    for stage in ("maps", "cache", "card"):
        assert config_hash(base, stage) != config_hash(other_maps, stage)
    assert len({config_hash(base, stage) for stage in registry()}) == len(registry())
