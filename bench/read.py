"""Read-path benchmark: framing, parse, decode to arrays (both readers), naive extraction,
tf.data.

Run on demand (not in the test suite)::

    .venv/bin/python bench/read.py [--records 200] [--repeats 3]

Writes a shard of the real sample record repeated ``--records`` times, then times each
stage side by side in one run, best of ``--repeats``, and prints scenarios/s and ratios.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from womd_tools.io import TFRecordReader, TFRecordWriter
from womd_tools.scenario import scenario_from_bytes
from womd_tools.scenario.decode import with_protobuf
from womd_tools.scenario.protos import scenario_pb2

SAMPLES = Path(
    os.environ.get("WOMD_SAMPLES_DIR", Path(__file__).parents[2] / "shared/womd_samples")
)

_STATE_FIELDS = (
    "center_x",
    "center_y",
    "center_z",
    "length",
    "width",
    "height",
    "heading",
    "velocity_x",
    "velocity_y",
    "valid",
)


def naive_extract(message) -> None:
    """Per-element Python objects, the way reference research code pulls arrays out."""
    states = [[[getattr(s, f) for f in _STATE_FIELDS] for s in t.states] for t in message.tracks]
    np.asarray(states)
    for feature in message.map_features:
        kind = feature.WhichOneof("feature_data")
        if kind in ("lane", "road_line", "road_edge"):
            np.asarray([[p.x, p.y, p.z] for p in getattr(feature, kind).polyline])
        elif kind in ("crosswalk", "speed_bump", "driveway"):
            np.asarray([[p.x, p.y, p.z] for p in getattr(feature, kind).polygon])
    for frame in message.dynamic_map_states:
        [(s.lane, s.state, s.stop_point.x, s.stop_point.y) for s in frame.lane_states]


def best_of(repeats: int, fn: Callable[[], int]) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--records", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    (sample,) = TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord")
    Scenario = scenario_pb2().Scenario
    with tempfile.TemporaryDirectory() as tmp:
        shard = Path(tmp) / "repeated.tfrecord"
        with TFRecordWriter(shard) as writer:
            for _ in range(args.records):
                writer.write(sample.data)

        def framing() -> int:
            return sum(1 for _ in TFRecordReader(shard))

        def parse() -> int:
            return sum(1 for r in TFRecordReader(shard) if Scenario.FromString(r.data))

        def decode() -> int:
            # The jobs' path: the compiled reader (womd_tools/scenario/_scenario_wire.c).
            return sum(1 for r in TFRecordReader(shard) if scenario_from_bytes(r.data))

        def decode_with_protobuf() -> int:
            # The reference reader: upb's parse, the states and points from the bytes by numpy.
            return sum(1 for r in TFRecordReader(shard) if with_protobuf(r.data))

        def naive() -> int:
            for r in TFRecordReader(shard):
                naive_extract(Scenario.FromString(r.data))
            return args.records

        stages = {
            "framing + CRC": framing,
            "framing + parse": parse,
            "framing + decode to arrays (compiled reader)": decode,
            "framing + parse + decode to arrays (protobuf reader)": decode_with_protobuf,
            "framing + parse + naive per-element extraction": naive,
        }
        try:
            import tensorflow as tf

            def tf_data() -> int:
                ds = tf.data.TFRecordDataset(str(shard))
                return sum(1 for r in ds if Scenario.FromString(r.numpy()))

            stages["tf.data framing + parse"] = tf_data
        except ImportError:
            print("(tensorflow not installed: the tf.data row is skipped; pip install -e '.[tf]')")

        rates = {name: args.records / best_of(args.repeats, fn) for name, fn in stages.items()}
    size_mb = len(sample.data) / 1e6
    print(f"{args.records} records of {size_mb:.2f} MB, best of {args.repeats}, one core")
    print(f"{'stage':50s} {'scenarios/s':>12s} {'ms/scenario':>12s}")
    for name, rate in rates.items():
        print(f"{name:50s} {rate:12.1f} {1e3 / rate:12.2f}")
    parse_ms = 1e3 / rates["framing + parse"]
    decode_ms = 1e3 / rates["framing + parse + decode to arrays (protobuf reader)"] - parse_ms
    naive_ms = 1e3 / rates["framing + parse + naive per-element extraction"] - parse_ms
    print(
        f"extraction only: arrays {decode_ms:.2f} ms, naive {naive_ms:.2f} ms, "
        f"speed-up {naive_ms / decode_ms:.1f}x"
    )
    compiled = rates["framing + decode to arrays (compiled reader)"]
    reference = rates["framing + parse + decode to arrays (protobuf reader)"]
    print(f"read + decode, compiled reader / protobuf reader: {compiled / reference:.2f}x")


if __name__ == "__main__":
    main()
