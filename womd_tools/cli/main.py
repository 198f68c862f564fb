"""``womd-prep``: one scheme for every command.

``womd-prep VERB [ARGS]`` where a verb reads naturally (``inspect PATH...``), and Hydra
overrides (``key=value``) for every setting of the configurable commands; ``VERB --help``
lists them with their defaults. Exit status: :data:`EXIT_STATUS`.
"""

from __future__ import annotations

import importlib
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FrameType

from womd_tools import __version__
from womd_tools.errors import ConfigError, WomdError


@dataclass(frozen=True)
class Verb:
    module: str  # womd_tools.cli.<module>, imported only when the verb runs
    synopsis: str
    about: str
    config: str | None = None  # conf/<config>.yaml, whose settings ``VERB --help`` lists
    ranges: str | None = None  # module:function, the declared range of each setting


# Each verb's module is imported only once the signal handling below is in place (so a
# Ctrl-C during the imports ends in one line too) and only for the verb that runs.
VERBS = {
    "inspect": Verb(
        "inspect_cmd",
        "inspect PATH... [--json] [--layout auto|scenario|tf_example]",
        "per file and record: scenario id, steps, tracks by type, map features by kind,\n"
        "signal frames and CRC status; --json prints one JSON document for machines.",
    ),
    "render": Verb(
        "render_cmd",
        "render input=PATH window=SCENARIO_ID[:INDEX] out=FILE.png [key=value...]",
        "draw one window: map, agents (boxes, history, future), routes, AV reference route.",
        "prep",
        "womd_tools.jobs.config:setting_ranges",
    ),
    "synth": Verb(
        "synth_cmd",
        "synth out=DIR num_scenarios=N duration_s=20 seed=S [key=value...]",
        "write a synthetic world: TFRecord shards of Scenario protos with reactive traffic\n"
        "and an AV driven by a planted cost.",
        "synth",
        "womd_tools.jobs.synth_job:setting_ranges",
    ),
    "interaction": Verb(
        "interaction_cmd",
        "interaction WORLD [--json]",
        "how much a synthetic world's agents react to the AV's plan: the plan's share of\n"
        "their 5 s residual variance, all agents and the interacting ones.",
    ),
    "files": Verb(
        "files_cmd",
        "files out=DIR|URI [stage=windows] [split=NAME]",
        "the committed Parquet files of a table, one per line (local paths or URIs): in a\n"
        "bucket, the table is these files, whatever else lies beside them.",
    ),
    "explore": Verb(
        "explore_cmd",
        "explore out=DIR|URI [window=SCENARIO_ID[:INDEX]] [split=NAME] [max_windows=50] "
        "[html=FILE]",
        "one self-contained HTML page (opens from disk) to page through windows: map, agents\n"
        "with history and future, every agent's routes, the reference route and filters.",
    ),
    "stage": Verb(
        "stage_cmd",
        "[job=NAME] stage=windows|maps|cache|card input=PATH... out=DIR|URI key=value...",
        "run one stage, or the chain of stages jobs/NAME.yaml names (windows: 7 s windows;\n"
        "maps: routes, crosswalks, filters; cache: AV-centric .npy arrays; card: data card\n"
        "with histograms); out= may be a bucket prefix (s3://, gs://) for windows and maps.",
        "prep",
        "womd_tools.jobs.config:setting_ranges",
    ),
}

EXIT_STATUS = """\
exit status: 0 done; 1 bad input data (more than max_error_share) or output that could
not be written; 2 a usage error (unknown command, invalid setting); 130 Ctrl-C; 143 SIGTERM.
Each failure is one line on stderr."""


def _indent(text: str) -> str:
    return "\n".join("        " + line for line in text.splitlines())


USAGE = (
    "usage: womd-prep COMMAND [ARGS...]\n"
    "       womd-prep [job=NAME] [stage=NAME] key=value...\n"
    "       womd-prep --version | COMMAND --help\n\ncommands:\n"
    + "".join(f"  {v.synopsis}\n{_indent(v.about)}\n" for v in VERBS.values())
    + f"\n{EXIT_STATUS}\n"
    + "\nPaths may be local or pyarrow.fs URIs (gs://, s3://). See README.md for the manual.\n"
)

Command = Callable[[Sequence[str]], int]


def _command(name: str) -> Command:
    module = importlib.import_module(f"womd_tools.cli.{VERBS[name].module}")
    command: Command = module.main
    return command


def _verb_help(name: str, args: Sequence[str]) -> str:
    """A verb's synopsis, what it does, and every setting with its default (the
    ``job=NAME`` given applied), from its config."""
    verb = VERBS[name]
    text = f"usage: womd-prep {verb.synopsis}\n\n{verb.about}\n"
    if verb.config is not None:
        from womd_tools.configs import conf_dir, settings_listing
        from womd_tools.jobs.compose import expand_job

        overrides = expand_job([a for a in args if "=" in a])
        listing = settings_listing(verb.config, overrides)
        ranges: dict[str, object] = {}
        if verb.ranges is not None:
            module, _, name = verb.ranges.partition(":")
            ranges = getattr(importlib.import_module(module), name)()
        width = max(len(key) for key, _ in listing)
        values = min(max(len(value) for _, value in listing), 16)
        text += (
            f"\nsettings (conf/{verb.config}.yaml; ??? = required), as key=value, "
            "with the values each may take:\n"
        )
        text += "".join(
            f"  {key:<{width}}  {value:<{values}}  {ranges.get(key, '')}".rstrip() + "\n"
            for key, value in listing
        )
        text += f"\nfrom {conf_dir() / (verb.config + '.yaml')}\n"
    return f"{text}\n{EXIT_STATUS}\n"


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``finally`` and ``with`` runs:
    temporaries are removed and the output lock is released, as on Ctrl-C."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, raised where it lands; a KeyboardInterrupt for every handler that expects
    one, but not that class itself: under ``python -m``, CPython 3.11 ends the process by
    SIGINT after a plain KeyboardInterrupt has left code run by exec() (dataclasses build
    their methods so, at import), even one caught here, and the status would be -2, not
    130. It checks for that exact class."""


RESUME = "finished shards are kept, rerun the same command to resume"
STOPPED = {
    signal.SIGINT: (130, f"interrupted (Ctrl-C); {RESUME}"),
    signal.SIGTERM: (143, f"terminated (SIGTERM); {RESUME}"),
}


class _Signals:
    """Raises :class:`Interrupted` / :class:`Terminated` where the signal lands and remembers
    that it came: the exception may land inside a library that turns it into another one
    (seen: SIGINT inside Hydra's composition came out of omegaconf as an AttributeError),
    and the job must still say it was stopped, and exit 130 or 143."""

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self._previous: dict[signal.Signals, object] = {}

    def _raise(self, signum: int, frame: FrameType | None) -> None:
        self.received = signal.Signals(signum)
        raise Interrupted if signum == signal.SIGINT else Terminated

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._raise) for sig in STOPPED}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            if handler is not None:  # None: set outside Python, nothing to give back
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
    if args[0] == "--version":
        print(f"womd-prep {__version__}")
        return 0
    if "=" in args[0] and args[0] not in VERBS:
        args = ["stage", *args]
    if args[0] not in VERBS or (args[0] == "stage" and len(args) == 1):
        print(f"womd-prep: unknown command {args[0]!r}\n\n{USAGE}", end="", file=sys.stderr)
        return 2
    with _Signals() as signals:
        try:
            # inspect and interaction take flags, and their parsers print their own help
            if args[0] not in ("inspect", "interaction") and {"-h", "--help"} & set(args):
                print(_verb_help(args[0], args[1:]), end="")
                return 0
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
