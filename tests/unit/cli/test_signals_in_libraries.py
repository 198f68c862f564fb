"""A signal that lands inside a library may come out as another exception (SIGINT in
Hydra's composition came out of omegaconf as an AttributeError, CI, 2026-12-15): the job
still says it was stopped, in one line, with the signal's exit status."""

from __future__ import annotations

import os
import signal

import pytest

from womd_tools.cli import main as cli


def _library_that_converts(sig):
    def command(args):
        try:
            os.kill(os.getpid(), sig)  # delivered before kill returns, in this thread
        except BaseException as err:
            raise AttributeError("'NoneType' object has no attribute 'x'") from err
        raise AssertionError("the signal was not delivered")

    return command


@pytest.mark.parametrize(
    ("sig", "status", "words"),
    [(signal.SIGINT, 130, "interrupted (Ctrl-C)"), (signal.SIGTERM, 143, "terminated")],
)
def test_a_converted_signal_still_stops_the_job_in_one_line(
    monkeypatch, capsys, sig, status, words
):
    monkeypatch.setattr(cli, "_command", lambda name: _library_that_converts(sig))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    assert cli.main(["inspect", "x"]) == status
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert words in lines[0]
    assert "rerun the same command" in lines[0]
    assert {s: signal.getsignal(s) for s in before} == before  # handlers given back


def test_other_errors_are_not_taken_for_signals(monkeypatch):
    def broken(args):
        raise AttributeError("a real bug")

    monkeypatch.setattr(cli, "_command", lambda name: broken)
    with pytest.raises(AttributeError, match="a real bug"):
        cli.main(["inspect", "x"])
