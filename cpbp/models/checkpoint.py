"""Loading a CMP network from a Lightning training checkpoint, without Lightning.

The checkpoint holds plain tensors and dicts (``weights_only=True``): the network's
hyperparameters under ``hyper_parameters["model"]`` and its weights under
``state_dict["net.*"]``, as :class:`cpbp.training.cmp_module.CMPModule` saves them.
"""

from __future__ import annotations

from pathlib import Path

import torch

from cpbp.models.cmp import CMP, CMPConfig
from womd_tools.errors import WomdError


class CheckpointError(WomdError, ValueError):
    """A checkpoint that is missing or is not a CMP training checkpoint."""


def load_network(checkpoint: str | Path) -> CMP:
    """The CMP network of a training checkpoint, on the CPU, in eval mode."""
    path = Path(checkpoint)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
        # Checkpoints from before map_tokens existed were trained on pooled tokens.
        config = CMPConfig(**{"map_tokens": "pooled", **raw["hyper_parameters"]["model"]})
        state = {k[4:]: v for k, v in raw["state_dict"].items() if k.startswith("net.")}
    except (RuntimeError, KeyError, TypeError, ValueError, OSError) as err:
        raise CheckpointError(f"{path}: not a CMP training checkpoint ({err})") from err
    network = CMP(config)
    try:
        network.load_state_dict(state)
    except RuntimeError as err:  # weights of another version of the network
        first = str(err).splitlines()[0]
        raise CheckpointError(
            f"{path}: its weights do not fit this version's CMP network ({first}); "
            "checkpoints from before the route decoder and per-agent modes (2026-12-22) "
            "must be retrained"
        ) from err
    return network.eval()
