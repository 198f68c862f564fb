"""The closed loop: drivers decide for the AV, a world moves on, the next decision sees what
their choices made of it.

``loop`` is the one loop and what a world offers it; ``synthetic`` is the reactive synthetic
world, ``logs`` the replay of logged scenes; ``drivers`` decide from the window the cache
would hold; ``metrics`` says what a run did; ``roster``, ``report`` and ``animation`` make
``evaluate.py report=closed_loop``.
"""
