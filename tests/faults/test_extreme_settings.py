"""Well-formed but extreme settings (a typo's extra zeros) are refused in one line before any
folder or array is made, or run within bounded time and memory; never a kernel's OOM kill,
a hang or a traceback.

The table of issue 33 comes first, each row through the real process; then every declared
range of ``prep``, ``synth`` and the torch side is probed at and beyond its bounds
in-process, a property test draws combinations of extremes, and (slow suite) every bound
runs the real job in a subprocess under an address-space limit.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.shards import write_shards
from womd_tools.configs import Range
from womd_tools.errors import ConfigError
from womd_tools.jobs.compose import compose
from womd_tools.jobs.config import setting_ranges as prep_ranges
from womd_tools.jobs.synth_job import compose_synth
from womd_tools.jobs.synth_job import setting_ranges as synth_ranges

REPO = Path(__file__).resolve().parents[2]
ADDRESS_SPACE = 12 * 2**30  # numba and torch reserve address space far beyond their use
PREP = [sys.executable, "-m", "womd_tools.cli.main"]


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def _run(argv: list[str], timeout: float, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        argv,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_limited,
        cwd=cwd,
    )


def _one_line_refusal(result: subprocess.CompletedProcess, *names: str) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr[-2000:]
    assert len(lines) == 1, lines
    for name in names:
        assert name in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def shard(tmp_path_factory, scenario_bytes) -> Path:
    """One TFRecord of two copies of the real sample scenario."""
    (path,) = write_shards(tmp_path_factory.mktemp("extreme_input"), scenario_bytes, 1, 2)
    return path


# --- the table, row by row, through the real process ------------------------------


@pytest.mark.parametrize(
    ("stage_args", "names"),
    [
        (["windows.num_agents=100000000"], ["windows.num_agents", "[1, 127]"]),
        (
            ["+stages=[windows,maps]", "maps.routes.max_routes=100000000"],
            ["maps.routes.max_routes", "[1, 32]"],
        ),
        # in range one by one, together far beyond the machine: the estimate refuses them
        (
            [
                "+stages=[windows,maps]",
                "windows.num_agents=127",
                "maps.routes.max_routes=32",
                "maps.routes.length_m=1000",
            ],
            ["GiB", "maps.routes.max_routes", "memory_budget_gb"],
        ),
    ],
)
def test_a_prep_job_refuses_what_would_exhaust_memory(tmp_path, shard, stage_args, names):
    out = tmp_path / "out"
    argv = [*PREP, "stage=windows", f"input={shard}", f"out={out}", "progress=false"]
    _one_line_refusal(_run([*argv, *stage_args], timeout=60), *names)
    assert not out.exists()


@pytest.mark.parametrize(
    ("synth_args", "names"),
    [
        (["traffic.vehicle_spacing_m=0"], ["traffic.vehicle_spacing_m", "[5, 1000]"]),
        (["duration_s=1e9"], ["duration_s", "(1, 60]"]),
        (["num_scenarios=10000000"], ["num_scenarios", "counterfactuals", "GiB"]),
    ],
)
def test_synth_refuses_a_world_that_would_hang_or_exhaust_memory(tmp_path, synth_args, names):
    out = tmp_path / "world"
    argv = [*PREP, "synth", f"out={out}", "num_scenarios=2", "progress=false"]
    _one_line_refusal(_run([*argv, *synth_args], timeout=60), *names)
    assert not out.exists()


@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("model.dim=-5", ["model.dim", "[1, 4096]"]),
        ("model.modes=0", ["model.modes"]),
        ("model.map_tokens=bogus", ["model.map_tokens", "points or pooled"]),
        ("data.batch_size=0", ["data.batch_size"]),
        ("model.dim=66", ["model.dim 66", "heads"]),
    ],
)
def test_train_refuses_a_bad_network_setting_before_any_data_is_made(tmp_path, override, names):
    data_root = tmp_path / "no_such_data"  # preparing it would be the first work
    argv = [
        sys.executable,
        "train.py",
        "model=cmp",
        "experiment=smoke",
        f"data.root={data_root}",
        f"hydra.run.dir={tmp_path / 'run'}",
        override,
    ]
    line = _one_line_refusal(_run(argv, timeout=120), *names)
    assert line.startswith("train.py: error: ")
    assert not data_root.exists()


def test_evaluate_refuses_a_bad_report_setting(tmp_path):
    argv = [
        sys.executable,
        "evaluate.py",
        "report=closed_loop",
        "report.weights=none.json",
        "report.workers=0",
        f"data.root={tmp_path / 'no_such_data'}",
        f"out={tmp_path / 'eval'}",
    ]
    line = _one_line_refusal(_run(argv, timeout=120), "report.workers", "[1, 1024]")
    assert line.startswith("evaluate.py: error: ")


# --- every declared range, at and beyond its bounds, in-process ---------------------------


def _beyond(allowed: Range) -> list[float]:
    values = []
    if allowed.low is not None:
        values.append(allowed.low if allowed.low_open else allowed.low - 1)
    if allowed.high is not None:
        values += [allowed.high + 1, allowed.high * 1000 + 1]
    return values


def _inside(allowed: Range) -> list[float]:
    low = allowed.low if allowed.low is not None else -1e9
    return [x for x in (low, allowed.high) if x is not None and allowed.holds(x)]


def _text(value: float, key: str, ranges: dict[str, Range]) -> str:
    """The value as an override of the setting's type (whole numbers for int settings)."""
    whole = all(float(x).is_integer() for x in (ranges[key].low or 0, ranges[key].high or 0))
    return str(int(value)) if whole and float(value).is_integer() else repr(float(value))


PREP_BASE = ["stage=windows", "+stages=[windows,maps,cache]", "input=/tmp", "out=/tmp/x"]
SYNTH_BASE = ["out=/tmp/x"]


def _compose_prep(overrides: list[str]) -> None:
    compose([*PREP_BASE, *overrides])


def _compose_synth(overrides: list[str]) -> None:
    compose_synth([*SYNTH_BASE, *overrides])


def _refusal(make, overrides: list[str]) -> str:
    """The ConfigError's message, or "" where the settings are accepted."""
    try:
        make(overrides)
    except ConfigError as err:
        return str(err)
    return ""


VERBS = [("prep", prep_ranges(), _compose_prep), ("synth", synth_ranges(), _compose_synth)]


@pytest.mark.parametrize(("verb", "ranges", "make"), VERBS, ids=[v[0] for v in VERBS])
def test_every_declared_range_is_enforced_at_its_bounds(verb, ranges, make):
    assert len(ranges) > 20, f"{verb} declares too few ranges"
    for key, allowed in ranges.items():
        for value in _beyond(allowed):
            with pytest.raises(ConfigError, match=f"{key.rsplit('.', 1)[-1]} must be in"):
                make([f"++{key}={_text(value, key, ranges)}"])
        for value in _inside(allowed):
            problem = _refusal(make, [f"++{key}={_text(value, key, ranges)}"])
            # only a rule between settings or the memory estimate may refuse a bound
            assert "must be in" not in problem, (key, value, problem)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_extreme_combination_is_a_setting_or_one_config_error(data):
    """Several settings at once, from anywhere on the number line: the typed builder either
    accepts them or raises one ConfigError, never another exception."""
    _, ranges, make = data.draw(st.sampled_from(VERBS))
    keys = data.draw(st.lists(st.sampled_from(sorted(ranges)), min_size=1, max_size=4))
    magnitudes = st.sampled_from([0, 1e-9, 0.5, 1, 7, 128, 1e4, 1e8, 1e15])
    overrides = []
    for key in dict.fromkeys(keys):
        value = data.draw(magnitudes) * data.draw(st.sampled_from([1, -1]))
        overrides.append(f"++{key}={_text(value, key, ranges)}")
    assert "\n" not in _refusal(make, overrides)


# --- every bound through the real process, bounded in time and memory -------------------


BOUNDS = [
    (verb, f"++{key}={_text(value, key, ranges)}")
    for verb, ranges, _ in VERBS
    for key, allowed in sorted(ranges.items())
    for value in _inside(allowed)
]


@pytest.mark.slow
@pytest.mark.parametrize(("verb", "override"), BOUNDS, ids=[f"{v}:{o[2:]}" for v, o in BOUNDS])
def test_every_bound_ends_in_bounded_time_and_memory(verb, override, shard):
    """Each setting at each bound of its range (the rest default), on a small input: the
    real job finishes, refuses in one line (exit 2) or quarantines the records it cannot
    take (exit 1), within two minutes, under a 12 GiB address-space limit, never with a
    traceback."""
    with tempfile.TemporaryDirectory() as out:
        if verb == "synth":
            argv = [*PREP, "synth", f"out={out}/w", "num_scenarios=1", "duration_s=9.1"]
        else:
            argv = [*PREP, "stage=windows", "+stages=[windows,maps,cache]", f"input={shard}"]
            argv.append(f"out={out}/prep")
        result = _run([*argv, override, "progress=false"], timeout=120)
    assert result.returncode in (0, 1, 2), result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    if result.returncode == 2:
        _one_line_refusal(result)


def _torch_side() -> list[tuple[str, type]]:
    from cpbp.closed_loop import report as closed_loop
    from cpbp.evaluation import explore, planning, prediction, recovery
    from cpbp.models.cmp import CMPConfig
    from cpbp.settings import CostLearning, DataSettings, Optimisation, Seed

    return [
        ("model", CMPConfig),
        ("model", Optimisation),
        ("model", CostLearning),
        ("data", DataSettings),
        ("", Seed),
        *(
            ("report", module.Settings)
            for module in (closed_loop, explore, planning, prediction, recovery)
        ),
    ]


def test_every_torch_side_range_is_enforced_at_its_bounds():
    """The network's, the data's, the optimiser's and every report's numbers."""
    from womd_tools.configs import declared_ranges, typed

    for where, cls in _torch_side():
        ranges = declared_ranges(cls)
        assert ranges, cls
        for key, allowed in ranges.items():
            if "." in key:  # a group's (report.world_settings: the world's), checked there
                continue
            whole = cls.__dataclass_fields__[key].type in ("int", "tuple[int, ...]")
            kind = int if whole else float
            for value in _beyond(allowed):
                raw = (
                    [kind(value)] if "tuple" in cls.__dataclass_fields__[key].type else kind(value)
                )
                with pytest.raises(
                    ConfigError, match=f"{where + '.' if where else ''}{key} must be in"
                ):
                    typed(cls, {key: raw}, where)
                with pytest.raises(ValueError, match=f"^{key} must be in"):
                    cls(**{key: tuple(raw) if isinstance(raw, list) else raw})  # in Python
