"""When an agent *interacts* with the AV: its positions under the AV's different plans end
more than ``INTERACTING_SPAN_M`` apart. One definition for the world's interaction report
(over all proposals, :mod:`womd_tools.synth.interaction`) and the counterfactual truth the
CMP network is scored on (over the stored plans, :mod:`cpbp.data.counterfactual`)."""

from __future__ import annotations

INTERACTING_SPAN_M = 0.5
