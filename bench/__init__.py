"""On-demand benchmarks (``bench/README.md``)."""

from pathlib import Path


def checkout(path: str) -> Path:
    """A ``--code`` argument: the checkout to measure, absolute, because the measured
    processes run in a scratch folder (``--code .`` names this one)."""
    return Path(path).resolve()
