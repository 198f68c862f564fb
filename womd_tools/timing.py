"""WOMD's clock, the one every step in this project counts in.

WOMD samples its tracks at 10 Hz; the windows, the tensor cache, the synthetic world, the
Frenet proposals and the planning baselines all step at that rate, so they read it here.
"""

from __future__ import annotations

STEPS_PER_S = 10
STEP_S = 1.0 / STEPS_PER_S  # 0.1 s


def steps(seconds: float) -> int:
    """The whole number of steps nearest ``seconds`` (5.0 s: 50; 9.1 s: 91)."""
    return round(seconds / STEP_S)
