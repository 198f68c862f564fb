"""``womd-prep interaction WORLD [--json]``: how much the agents of a synthetic world react
to the AV's plan (:mod:`womd_tools.synth.interaction`), and how much a planner can win at
most by predicting that reaction (the reaction headroom, :mod:`womd_tools.synth.headroom`)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from womd_tools.errors import InputError
from womd_tools.synth import headroom
from womd_tools.synth.files import DECISIONS_FILE, WORLD_FILE
from womd_tools.synth.interaction import Reactions, markdown, report


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="womd-prep interaction", description=__doc__)
    parser.add_argument("world", type=Path, help="a womd-prep synth out= folder")
    parser.add_argument("--json", action="store_true", help="one JSON document")
    args = parser.parse_args(list(argv))
    world_file = args.world / WORLD_FILE
    if not world_file.is_file():
        raise InputError(f"{args.world}: no {WORLD_FILE}; is it a womd-prep synth out= folder?")
    settings = json.loads(world_file.read_text())["settings"]["world"]
    # Decisions at the windows' current steps: the ones the logs and the cache hold.
    reactions = Reactions.read(args.world / DECISIONS_FILE, int(settings["first_decision_step"]))
    rows = report(reactions)
    headrooms = headroom.report(headroom.Rankings.read(args.world))
    if args.json:
        doc = {
            "reactions": [
                {"group": g, "subset": s, "logged_plans": asdict(a), "any_proposal": asdict(b)}
                for g, s, a, b in rows
            ],
            "headroom": [asdict(h) for h in headrooms],
        }
        print(json.dumps(doc, indent=1))
    else:
        print(
            f"{args.world}: the AV's plan's share of the observed agents' 5 s residual "
            "variance (against constant velocity), P-weighted over its proposals; "
            "interacting = positions span > 0.5 m across proposals"
        )
        print(markdown(rows), end="")
        print(
            "\nreaction headroom: the planted cost's ranking of each decision's proposals, "
            "each against its own rollout (world), all against the chosen proposal's "
            "(logged futures, the oracle) and all against the one that carries on "
            "(reference: nobody reacts); 95 % intervals bootstrap the scenarios"
        )
        print(headroom.markdown(headrooms), end="")
    return 0
