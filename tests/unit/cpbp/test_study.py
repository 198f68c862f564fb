"""The study runner: each step once, in order, a rerun resuming after the step that failed,
parallel steps at the same time, seeds expanded; through the real ``study.py`` process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from cpbp.study import StepFailed, Study, _groups
from womd_tools.errors import ConfigError

ROOT = Path(__file__).resolve().parents[3]


def _python(code: str) -> list[str]:
    return ["-c", code]


def _tiny_study(root: Path) -> dict:
    """Three steps: one that counts its runs, one that fails until ``ok`` exists, and one
    per seed after them."""
    count = _python(f"open({str(root / 'count')!r}, 'a').write('x')")
    flaky = _python(f"import os, sys; sys.exit(0 if os.path.exists({str(root / 'ok')!r}) else 3)")
    write = _python("import sys; open(sys.argv[1], 'w').write(sys.argv[2])")
    return {
        "root": str(root),
        "seeds": [4, 7],
        "steps": [
            {"name": "count", "run": "python", "args": count},
            {"name": "flaky", "run": "python", "args": flaky},
            {
                "name": "after {seed}",
                "run": "python",
                "args": [*write, f"{root}/after-{{seed}}", "{seeds:s%}"],
            },
        ],
    }


def test_a_study_runs_each_step_once_and_resumes_after_the_step_that_failed(tmp_path):
    study = Study.of(OmegaConf.create(_tiny_study(tmp_path)))
    lines: list[str] = []
    with pytest.raises(StepFailed, match=r"flaky failed with exit status 3: see .*flaky\.log"):
        study.run(lines.append)
    assert (tmp_path / "count").read_text() == "x"
    assert not (tmp_path / "after-4").exists()
    (tmp_path / "ok").touch()
    study.run(lines.append)
    assert (tmp_path / "count").read_text() == "x"  # done before: not run again
    assert "study: count: done before, skipped" in lines
    assert (tmp_path / "after-4").read_text() == "s4,s7"
    assert (tmp_path / "after-7").read_text() == "s4,s7"
    times = (tmp_path / "times.tsv").read_text().splitlines()
    assert [t.split("\t")[0] for t in times] == ["count", "flaky", "after 4", "after 7"]


def test_parallel_steps_run_at_the_same_time(tmp_path):
    # Each waits for the other's file: both finish only if they run side by side.
    wait = (
        "import os, sys, time; open(sys.argv[1], 'w').close(); end = time.time() + 60\n"
        "while not os.path.exists(sys.argv[2]):\n"
        "    time.sleep(0.05)\n"
        "    if time.time() > end: sys.exit(4)\n"
    )
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    steps = [
        {"name": "a", "run": "python", "parallel": True, "args": ["-c", wait, a, b]},
        {"name": "b", "run": "python", "parallel": True, "args": ["-c", wait, b, a]},
    ]
    Study.of(OmegaConf.create({"root": str(tmp_path), "parallel": 2, "steps": steps})).run()
    assert (tmp_path / ".study" / "a.done").is_file()
    assert (tmp_path / ".study" / "b.done").is_file()


def test_seed_in_a_step_run_once_is_the_first_seed(tmp_path):
    steps = [
        {"name": "each {seed}", "run": "python", "args": ["{seed}"]},
        {"name": "once", "run": "python", "args": ["{seed}/{first_seed}"]},
    ]
    study = Study.of(OmegaConf.create({"root": str(tmp_path), "seeds": [4, 7], "steps": steps}))
    assert [(s.name, s.args) for s in study.steps] == [
        ("each 4", ("4",)),
        ("each 7", ("7",)),
        ("once", ("4/4",)),
    ]


def test_a_named_parallel_run_waits_for_the_run_before_it(tmp_path):
    """``parallel: true`` then ``parallel: scoring``: two runs, the second started only
    once the first has finished (each scoring step finds both files of the first)."""
    make = "import sys, time; time.sleep(0.3); open(sys.argv[1], 'w').close()"
    need = "import os, sys; sys.exit(0 if all(map(os.path.exists, sys.argv[1:])) else 5)"
    made = [str(tmp_path / "x"), str(tmp_path / "y")]
    steps = [
        {"name": f"make {k}", "run": "python", "parallel": True, "args": ["-c", make, path]}
        for k, path in enumerate(made)
    ] + [
        {"name": f"score {k}", "run": "python", "parallel": "scoring", "args": ["-c", need, *made]}
        for k in range(2)
    ]
    study = Study.of(OmegaConf.create({"root": str(tmp_path), "parallel": 4, "steps": steps}))
    assert [[s.name for s in g] for g in _groups(study.steps)] == [
        ["make 0", "make 1"],
        ["score 0", "score 1"],
    ]
    study.run()
    assert (tmp_path / ".study" / "score_1.done").is_file()


@pytest.mark.parametrize(
    ("steps", "message"),
    [
        ([{"name": "x", "run": "bash"}], "needs a name and run: one of"),
        ([{"run": "python"}], "needs a name"),
        ([{"name": "x", "run": "python"}, {"name": "x", "run": "python"}], "names repeat"),
    ],
)
def test_a_study_with_bad_steps_is_refused(tmp_path, steps, message):
    with pytest.raises(ConfigError, match=message):
        Study.of(OmegaConf.create({"root": str(tmp_path), "steps": steps}))


def test_study_py_runs_a_study_from_a_config_folder_and_fails_in_one_line(tmp_path):
    conf = tmp_path / "conf" / "study"
    conf.mkdir(parents=True)
    out = tmp_path / "out"
    (conf / "tiny.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(_tiny_study(out))))
    command = [sys.executable, "study.py", "study=tiny", f"--config-dir={tmp_path / 'conf'}"]
    failed = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert failed.returncode == 1
    assert (
        failed.stderr.strip()
        .splitlines()[-1]
        .startswith("study.py: error: flaky failed with exit status 3: see ")
    ), failed.stderr
    (out / "ok").touch()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "study: count: done before, skipped" in done.stdout
    assert (out / "after-7").read_text() == "s4,s7"


def test_skipped_steps_are_left_out_and_run_later(tmp_path):
    cfg = _tiny_study(tmp_path) | {"skip": ["flaky", "after 7"]}
    (tmp_path / "ok").touch()
    lines: list[str] = []
    Study.of(OmegaConf.create(cfg)).run(lines.append)
    assert "study: flaky: skipped (study.skip)" in lines
    assert (tmp_path / "after-4").is_file()
    assert not (tmp_path / "after-7").exists()
    (tmp_path / "after-4").write_text("old")
    Study.of(OmegaConf.create(_tiny_study(tmp_path))).run(lines.append)
    assert (tmp_path / "after-7").is_file()
    # flaky ran this time, so the steps after it ran again: after-4 is made anew
    assert (tmp_path / "after-4").read_text() == "s4,s7"
    assert (tmp_path / "count").read_text() == "x"  # before flaky: done, not run again
    with pytest.raises(ConfigError, match="no such steps"):
        Study.of(OmegaConf.create(_tiny_study(tmp_path) | {"skip": ["nothing"]}))


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_study_stops_its_running_steps_and_they_run_again(tmp_path, signum, status):
    """The real ``study.py`` process: two parallel steps that would run a minute, the
    signal sent to the study alone (as a scheduler sends it); both steps end with it, the
    study exits with the signal's status in one line, and nothing is marked done."""
    conf = tmp_path / "conf" / "study"
    conf.mkdir(parents=True)
    out = tmp_path / "out"
    wait = _python(
        "import os, sys, time; open(sys.argv[1], 'w').write(str(os.getpid())); time.sleep(60)"
    )
    steps = [
        {"name": f"long {k}", "run": "python", "parallel": True, "args": [*wait, f"{out}/pid{k}"]}
        for k in (1, 2)
    ]
    steps.append({"name": "after", "run": "python", "args": _python("pass")})
    (conf / "tiny.yaml").write_text(
        OmegaConf.to_yaml(OmegaConf.create({"root": str(out), "parallel": 2, "steps": steps}))
    )
    command = [sys.executable, "study.py", "study=tiny", f"--config-dir={tmp_path / 'conf'}"]
    study = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pids = [out / "pid1", out / "pid2"]
    deadline = time.monotonic() + 60
    while not all(p.is_file() and p.read_text() for p in pids):
        assert time.monotonic() < deadline, "the steps did not start"
        time.sleep(0.1)
    study.send_signal(signum)
    _, err = study.communicate(timeout=30)
    assert study.returncode == status
    last = err.decode().strip().splitlines()[-1]
    assert last.startswith(f"study.py: stopped by {signal.Signals(signum).name}; "), last
    assert "long 1" in last
    assert "long 2" in last
    for p in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(int(p.read_text()), 0)
    assert not list((out / ".study").glob("*.done"))
