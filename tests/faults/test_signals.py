"""Real signals at random moments: SIGKILL, SIGTERM or SIGINT, to the ``womd-prep`` process
alone or to its whole process group (a terminal's Ctrl-C, a scheduler killing a job), over
a multi-shard windows + maps + cache job with two worker processes and over ``synth``.
Seeded: trial ``i`` draws its signal, target and moment from ``default_rng(i)``; the moment
counts from when the interpreter catches signals.

Each trial then checks what a user relies on: no process of the job is left; a job stopped
by SIGTERM or SIGINT said so in one line, released its lock and left no temporary; and
the rerun of the same command gives exactly the contents of an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.shards import prep_contents, process_group_gone, temporaries, write_shards

TRIALS = 20
SIGNALS = (signal.SIGKILL, signal.SIGTERM, signal.SIGINT)
STATUS = {signal.SIGKILL: -9, signal.SIGTERM: 143, signal.SIGINT: 130}

PREP = ["stage=windows", "+stages=[windows,maps,cache]", "progress=false"]
PREP += ["executor=process", "executor.workers=2"]
PREP_DONE = "output: "  # the last line a stage job prints
SYNTH = ["synth", "num_scenarios=4", "duration_s=9.1", "seed=3", "scenarios_per_shard=1"]
SYNTH += ["progress=false"]
SYNTH_DONE = "synth: 4 scenarios"


def _command(args):
    return [sys.executable, "-m", "womd_tools.cli.main", *args]


def _timed(args):
    started = time.monotonic()
    result = subprocess.run(_command(args), capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    return time.monotonic() - started


def _wait_until_python_catches_signals(process, limit_s=30.0):
    """Until the interpreter has its signal handlers (SIGINT among the signals the process
    catches, ``/proc/PID/status``) or the process has ended: a signal before that meets the
    interpreter's own start-up, which no code of this project runs in (seen once in CI on a
    loaded machine: SIGINT 0.25 s after the process began killed it by the default action)."""
    caught = 1 << (signal.SIGINT - 1)
    status = Path(f"/proc/{process.pid}/status")
    ends = time.monotonic() + limit_s
    while process.poll() is None and time.monotonic() < ends:
        try:
            masks = [
                line.split()[1]
                for line in status.read_text().splitlines()
                if line.startswith("SigCgt:")
            ]
        except FileNotFoundError:  # no /proc here
            return
        if masks and int(masks[0], 16) & caught:
            return
        time.sleep(0.002)


def _interrupt(args, out, seed, duration, done):
    """Starts the command, signals it at a random moment of its usual duration, checks
    what the signal left; returns what was sent (for the failure message). ``done`` is
    the start of the command's last line on stdout."""
    rng = np.random.default_rng(seed)
    sig = SIGNALS[int(rng.integers(len(SIGNALS)))]
    to_group = bool(rng.integers(2))
    delay = float(rng.uniform(0.2, duration))
    process = subprocess.Popen(
        _command(args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    _wait_until_python_catches_signals(process)
    time.sleep(delay)
    if process.poll() is None:
        (os.killpg if to_group else os.kill)(process.pid, sig)
    out_text, err = process.communicate(timeout=120)
    sent = f"{sig.name} to the {'group' if to_group else 'process'} after {delay:.2f} s"
    assert process_group_gone(process.pid), f"{sent}: a process of the job is still running"
    if process.returncode == 0 or (done in out_text and not err):
        # Done before the signal, or the signal came while the interpreter was shutting
        # down after the job's last line (Python's own handlers are gone by then).
        return sent + " (it had finished)"
    assert process.returncode == STATUS[sig], f"{sent}: status {process.returncode}\n{err}"
    if sig != signal.SIGKILL:
        lines = err.strip().splitlines()
        assert len(lines) == 1, f"{sent}: {err}"
        assert "rerun the same command to resume" in lines[0]
        assert not (out / "_lock").exists(), f"{sent}: the lock was kept"
        assert not temporaries(out), f"{sent}: temporaries were left"
    return sent


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("signals_input")
    write_shards(folder, scenario_bytes, 8, 3)
    return folder


@pytest.fixture(scope="module")
def prep_reference(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("signals_prep_reference")
    duration = _timed([*PREP, f"input={shards}", f"out={out}"])
    return prep_contents(out), duration


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(TRIALS))
def test_prep_signalled_at_random_then_rerun_equals_uninterrupted(
    shards, prep_reference, tmp_path, trial
):
    reference, duration = prep_reference
    args = [*PREP, f"input={shards}", f"out={tmp_path}"]
    sent = _interrupt(args, tmp_path, trial, duration, PREP_DONE)
    resumed = subprocess.run(_command(args), capture_output=True, text=True)
    assert resumed.returncode == 0, f"{sent}: {resumed.stderr[-2000:]}"
    assert prep_contents(tmp_path) == reference, sent


def _world_bytes(out):
    """Every file of a synthetic world folder by name, hashed (the lock excluded: none)."""
    return {
        p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def synth_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("signals_synth_reference")
    duration = _timed([*SYNTH, f"out={out}"])
    return _world_bytes(out), duration


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(TRIALS))
def test_synth_signalled_at_random_then_rerun_equals_uninterrupted(
    synth_reference, tmp_path, trial
):
    reference, duration = synth_reference
    args = [*SYNTH, f"out={tmp_path}"]
    sent = _interrupt(args, tmp_path, 1000 + trial, duration, SYNTH_DONE)
    resumed = subprocess.run(_command(args), capture_output=True, text=True)
    assert resumed.returncode == 0, f"{sent}: {resumed.stderr[-2000:]}"
    assert _world_bytes(tmp_path) == reference, sent
