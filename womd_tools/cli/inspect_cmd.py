"""``womd-prep inspect PATH...``: what is in each file, record by record."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from womd_tools.errors import InputError
from womd_tools.io.inputs import expand_inputs
from womd_tools.scenario.reader import LAYOUTS, ScenarioRecord, read_scenarios


def summarize(record: ScenarioRecord) -> dict[str, Any]:
    """One record's summary as plain JSON-able values."""
    row: dict[str, Any] = {
        "record": record.record_index,
        "offset": record.offset,
        "bytes": record.num_bytes,
        "status": "ok" if record.error is None else type(record.error).__name__,
    }
    if record.error is not None:
        row["error"] = record.error.problem
        return row
    s = record.scenario
    assert s is not None
    row.update(
        scenario_id=s.scenario_id,
        layout=s.extras.get("layout", ""),
        steps=s.num_steps,
        current_index=s.current_index,
        sdc_index=s.sdc_index,
        tracks=s.tracks.num_tracks,
        tracks_by_type=s.tracks.count_by_type(),
        tracks_to_predict=len(s.tracks_to_predict),
        map_features=sum(s.map.count_by_kind().values()),
        map_features_by_kind=s.map.count_by_kind(),
        signal_lanes=int(s.signals.lane_ids.shape[0]),
        signal_frames=s.signals.num_frames,
    )
    return row


def inspect_file(path: str, layout: str) -> dict[str, Any]:
    records = [summarize(r) for r in read_scenarios(path, layout=layout)]
    return {
        "path": path,
        "records": records,
        "num_records": len(records),
        "num_bad": sum(r["status"] != "ok" for r in records),
    }


def _format(file: dict[str, Any]) -> str:
    lines = [f"{file['path']}: {file['num_records']} records, {file['num_bad']} bad"]
    for r in file["records"]:
        head = f"  record {r['record']} @ byte {r['offset']} ({r['bytes']} B)"
        if r["status"] != "ok":
            lines.append(f"{head}: {r['status']}: {r['error']}")
            continue
        tracks = ", ".join(f"{n} {k}" for k, n in r["tracks_by_type"].items() if n)
        kinds = ", ".join(f"{n} {k}" for k, n in r["map_features_by_kind"].items() if n)
        lines += [
            f"{head}: CRC ok, {r['layout']} layout",
            f"    scenario {r['scenario_id']}: {r['steps']} steps, current index "
            f"{r['current_index']}, sdc index {r['sdc_index']}",
            f"    {r['tracks']} tracks ({tracks}); {r['tracks_to_predict']} to predict",
            f"    {r['map_features']} map features ({kinds or 'none'})",
            f"    {r['signal_frames']} signal frames over {r['signal_lanes']} lanes",
        ]
    return "\n".join(lines)


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="womd-prep inspect", description=__doc__)
    parser.add_argument(
        "paths", nargs="+", help="TFRecord files, folders of them or globs (local paths or URIs)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON document")
    parser.add_argument("--layout", choices=LAYOUTS, default="auto")
    args = parser.parse_args(argv)
    files = []
    for spec in args.paths:  # files, folders, globs and URIs, as the stage jobs take them
        try:
            paths = expand_inputs((spec,))
        except InputError as err:
            files.append({"path": spec, "error": str(err), "records": [], "num_bad": 1})
            continue
        for path in paths:
            try:
                files.append(inspect_file(path, args.layout))
            except InputError as err:
                files.append({"path": path, "error": str(err), "records": [], "num_bad": 1})
    if args.json:
        json.dump({"files": files}, sys.stdout, indent=2)
        print()
    else:
        for file in files:
            print(file["error"] if "error" in file else _format(file))
    return 1 if any(f["num_bad"] for f in files) else 0
