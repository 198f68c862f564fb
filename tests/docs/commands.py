"""The commands of the users' manual, as a user would paste them: the fenced blocks that a
``<!-- runnable -->`` line marks, a command per line (``\\`` continues one), parsed the way
each program parses its settings, without running it."""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

MARK = "<!-- runnable -->"
PROGRAMS = ("womd-prep", "train.py", "evaluate.py", "study.py")


@dataclass(frozen=True)
class Command:
    page: str
    line: int
    program: str  # one of PROGRAMS
    args: list[str]

    def __str__(self) -> str:
        return f"{self.page}:{self.line}: {self.program} {' '.join(self.args)}"


def marked_blocks(path: Path) -> list[tuple[int, list[str]]]:
    """``(first line number, lines)`` of every fenced block right after a mark."""
    lines, blocks = path.read_text().splitlines(), []
    for k, line in enumerate(lines):
        if line.strip() != MARK:
            continue
        if k + 1 >= len(lines) or not lines[k + 1].startswith("```"):
            raise ValueError(f"{path}:{k + 1}: {MARK} must sit right above a fenced block")
        end = next(j for j in range(k + 2, len(lines)) if lines[j].startswith("```"))
        blocks.append((k + 3, lines[k + 2 : end]))
    return blocks


def commands(path: Path, root: Path) -> list[Command]:
    """Every command of the marked blocks of ``path``; a line that runs none of
    :data:`PROGRAMS` (``cd``, ``export``, ``make``) is left out."""
    found = []
    for first, block in marked_blocks(path):
        joined: list[tuple[int, str]] = []
        for k, line in enumerate(block):
            if joined and joined[-1][1].endswith("\\"):
                joined[-1] = (joined[-1][0], joined[-1][1][:-1] + " " + line.strip())
            else:
                joined.append((first + k, line))
        for number, line in joined:
            words = shlex.split(line, comments=True)
            while words and re.fullmatch(r"[A-Z_]+=\S*", words[0]):  # VAR=value prefixes
                words = words[1:]
            for k, word in enumerate(words):
                name = Path(word).name
                if name in PROGRAMS:
                    page = str(path.relative_to(root))
                    found.append(Command(page, number, name, words[k + 1 :]))
                    break
    return found


def parse(program: str, args: list[str]) -> None:
    """Parses ``args`` as ``program`` parses its settings (composed, type- and
    range-checked), runs nothing; raises what the program would report."""
    if program == "womd-prep":
        _parse_prep(args)
    elif program == "study.py":
        from cpbp.study import Study

        study = Study.of(_compose("study", args).study)
        for step in study.steps:  # each step is a command too
            if step.program in ("train", "evaluate", "womd-prep"):
                name = {"train": "train.py", "evaluate": "evaluate.py"}.get(
                    step.program, "womd-prep"
                )
                parse(name, list(step.args))
    else:
        _parse_researcher(program.removesuffix(".py"), args)


def _parse_prep(args: list[str]) -> None:
    from womd_tools.cli.main import VERBS
    from womd_tools.jobs.compose import compose
    from womd_tools.jobs.synth_job import compose_synth

    if not args or args[0].startswith("-"):
        return
    if args[0] == "synth":
        compose_synth(args[1:])
    elif "=" in args[0] or args[0].startswith("+"):
        compose(args)
    elif args[0] not in VERBS:
        raise ValueError(f"womd-prep has no verb {args[0]!r}")


def _compose(config: str, args: list[str]):
    """The program's config as its Hydra app composes it (``${hydra:...}`` resolvable)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import open_dict

    from womd_tools.configs import conf_dir

    with initialize_config_dir(str(conf_dir()), version_base="1.3"):
        cfg = compose(config, overrides=args, return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)  # what ${hydra:...} reads
    with open_dict(cfg):
        del cfg["hydra"]  # the app's config, as the app receives it
    return cfg


def _parse_researcher(config: str, args: list[str]) -> None:
    import importlib

    from cpbp.settings import CostLearning, check_common, settings_of, training_settings

    cfg = _compose(config, args)
    if config == "train":
        if cfg.model.name == "cmp":
            training_settings(cfg)
        else:
            check_common(cfg)
            settings_of(CostLearning, cfg.model, "model")
        return
    check_common(cfg)
    module = importlib.import_module(str(cfg.report._target_).rsplit(".", 1)[0])
    if module.__name__ == "cpbp.closed_loop.report":
        module.report_settings(cfg.report)  # the report's own reading of its settings
    elif hasattr(module, "Settings"):
        settings_of(module.Settings, cfg.report, "report")
