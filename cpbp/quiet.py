"""What Lightning and torch print that a user of this project cannot act on, left out of
every run (each Trainer this project makes calls :func:`quiet_lightning`); progress bars,
model summaries and real warnings stay.

- Lightning advertises a cloud logger ("💡 Tip: ... litlogger") once per Trainer.
- Lightning's ``_pytree`` builds torch's ``LeafSpec``, which torch deprecates: Lightning's to
  mend, not the user's (the tests ignore the same warning, ``pyproject.toml``).
"""

from __future__ import annotations

import logging
import warnings

TIP_PREFIX = "💡 Tip"


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(TIP_PREFIX)


def quiet_lightning() -> None:
    """Installs the filters once (idempotent)."""
    logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _DropTips) for f in logger.filters):
        logger.addFilter(_DropTips())
    warnings.filterwarnings(
        "ignore",
        message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        category=FutureWarning,
    )
