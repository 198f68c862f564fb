"""``womd-prep``: one scheme for every command.

``womd-prep VERB [ARGS]`` where a verb reads naturally (``inspect PATH...``), and Hydra
overrides (``key=value``) for every setting of the configurable commands. Exit status: 0 on
success, 1 when input data had errors or output could not be written, 2 on a usage error
(an unknown command, an invalid setting), 130 on Ctrl-C and 143 on SIGTERM; each failure is
one line on stderr.
"""

from __future__ import annotations

import importlib
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType

from womd_tools.errors import ConfigError, WomdError

USAGE = """\
usage: womd-prep COMMAND [ARGS...]
       womd-prep [job=NAME] [stage=NAME] key=value...

commands:
  inspect PATH... [--json] [--layout auto|scenario|tf_example]
        per file and record: scenario id, steps, tracks by type, map features by kind,
        signal frames and CRC status; --json prints one JSON document for machines.
  render input=PATH window=SCENARIO_ID[:INDEX] out=FILE.png [key=value...]
        draw one window: map, agents (boxes, history, future), routes, AV reference route.
  synth out=DIR num_scenarios=N duration_s=20 seed=S [key=value...]
        write a synthetic world: TFRecord shards of Scenario protos with reactive traffic
        and an AV driven by a planted cost (settings: conf/synth.yaml).
  interaction WORLD [--json]
        how much a synthetic world's agents react to the AV's plan: the plan's share of
        their 5 s residual variance, all agents and the interacting ones.
  job=NAME key=value...
        run the chain of stages that jobs/NAME.yaml names, with overrides.
  stage=windows|maps|cache|card input=PATH... out=DIR key=value...
        run one stage (windows: 7 s windows; maps: routes, crosswalks, filters; cache:
        AV-centric .npy arrays; card: data card with histograms). Settings and their
        defaults: conf/prep.yaml (executor=sequential|process, executor.workers=N, force=true,
        windows.stride=10, split.fractions={train:0.8,test:0.2}, ...).

Paths may be local or pyarrow.fs URIs (gs://, s3://). See README.md for the full manual.
"""

Command = Callable[[Sequence[str]], int]
# Each command's module, imported only once the signal handling below is in place (so a
# Ctrl-C during the imports ends in one line too) and only for the command that runs.
COMMANDS = {
    "inspect": "inspect_cmd",
    "render": "render_cmd",
    "synth": "synth_cmd",
    "interaction": "interaction_cmd",
    "stage": "stage_cmd",
}


def _command(name: str) -> Command:
    module = importlib.import_module(f"womd_tools.cli.{COMMANDS[name]}")
    command: Command = module.main
    return command


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``finally`` and ``with`` runs:
    temporaries are removed and the output lock is released, as on Ctrl-C."""


RESUME = "finished shards are kept, rerun the same command to resume"
STOPPED = {
    signal.SIGINT: (130, f"interrupted (Ctrl-C); {RESUME}"),
    signal.SIGTERM: (143, f"terminated (SIGTERM); {RESUME}"),
}


class _Signals:
    """Raises ``KeyboardInterrupt`` / ``Terminated`` where the signal lands and remembers
    that it came: the exception may land inside a library that turns it into another one
    (seen: SIGINT inside Hydra's composition came out of omegaconf as an AttributeError),
    and the job must still say it was stopped, and exit 130 or 143."""

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self._previous: dict[signal.Signals, object] = {}

    def _raise(self, signum: int, frame: FrameType | None) -> None:
        self.received = signal.Signals(signum)
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._raise) for sig in STOPPED}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]

    def stopped_by(self, err: BaseException) -> signal.Signals | None:
        if self.received is not None:
            return self.received
        if isinstance(err, KeyboardInterrupt):
            return signal.SIGINT
        return signal.SIGTERM if isinstance(err, Terminated) else None


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE, end="")
        return 0 if args else 2
    if "=" in args[0] and args[0] not in COMMANDS:
        args = ["stage", *args]
    if args[0] not in COMMANDS or (args[0] == "stage" and len(args) == 1):
        print(f"womd-prep: unknown command {args[0]!r}\n\n{USAGE}", end="", file=sys.stderr)
        return 2
    with _Signals() as signals:
        try:
            return _command(args[0])(args[1:])
        except BaseException as err:
            sig = signals.stopped_by(err)
            if sig is not None:
                status, line = STOPPED[sig]
            elif isinstance(err, ConfigError):
                status, line = 2, f"error: {err}"
            elif isinstance(err, WomdError):
                status, line = 1, f"error: {err}"
            elif isinstance(err, OSError):
                # A full disk, a read-only or vanished folder: one line; finished shards
                # stay finished and a rerun resumes from them.
                where = f"{err.filename}: " if err.filename else ""
                status, line = 1, f"error: {where}{err.strerror or err}; {RESUME}"
            else:
                raise
            print(f"womd-prep: {line}", file=sys.stderr)
            return status


if __name__ == "__main__":
    sys.exit(main())
