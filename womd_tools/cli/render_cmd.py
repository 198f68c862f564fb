"""``womd-prep render input=PATH window=SCENARIO_ID[:INDEX] out=FILE.png [overrides]``.

The window index defaults to 0, the first window of the scenario."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from womd_tools.cli.settings import window_key
from womd_tools.errors import ConfigError, InputError
from womd_tools.io.inputs import expand_inputs
from womd_tools.jobs.compose import compose
from womd_tools.maps.context import map_context
from womd_tools.scenario.reader import read_scenarios


def main(argv: Sequence[str]) -> int:
    from womd_tools.render import render_window

    args = dict(
        a.split("=", 1) for a in argv if "=" in a and a.split("=", 1)[0] in ("window", "out")
    )
    rest = [a for a in argv if a.split("=", 1)[0] not in ("window", "out")]
    if "window" not in args or "out" not in args:
        raise ConfigError("render needs window=SCENARIO_ID[:INDEX] and out=FILE.png")
    scenario_id, index = window_key(args["window"])
    image = Path(args["out"])
    settings = compose([*rest, f"out={image.parent.absolute()}"])
    for path in expand_inputs(settings.inputs):
        for record in read_scenarios(path, layout=settings.layout):
            scenario = record.scenario
            if scenario is None or scenario.scenario_id != scenario_id:
                continue
            from womd_tools.windows.extract import windows_from_scenario

            windows = windows_from_scenario(scenario, settings.windows)
            rows = [k for k, w in enumerate(windows.window_index.tolist()) if w == index]
            if not rows:
                raise InputError(f"scenario {scenario_id} has no window {index}")
            context = map_context(scenario, windows, settings.maps)
            image.parent.mkdir(parents=True, exist_ok=True)
            render_window(scenario, windows, context, rows[0], image)
            print(f"wrote {image}")
            return 0
    raise InputError(f"scenario {scenario_id} is in none of the inputs")
