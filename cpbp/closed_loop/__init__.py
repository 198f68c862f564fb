"""The closed loop: drivers decide for the AV, a world moves on, the next decision sees what
their choices made of it.

``drivers`` decide from the window the cache would hold; ``synthetic`` is the reactive
synthetic world, ``logs`` the replay of logged scenes; ``metrics`` / ``log_metrics`` say
what a run did; ``report`` and ``animation`` make ``evaluate.py report=closed_loop``.
"""
