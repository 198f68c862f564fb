"""WOMD dataset tooling: reading, decoding, windowing and Parquet stage jobs.

Data flows one way: ``io`` (TFRecord framing, filesystems) -> ``scenario`` (typed numpy
arrays) -> stage jobs. Nothing in this package imports torch or lightning.
"""

__version__ = "0.1.0"
