"""The prep stages, one module each defining ``STAGE`` (:mod:`womd_tools.jobs.stage`): thin
declarations over the content they run (``windows/``, ``maps/``, ``cache/``, ``cards.py``)."""
