# The compiled Scenario reader (_scenario_wire.c); decode.py reads its tuple.
from typing import Any

def decode(data: bytes, /) -> tuple[Any, ...] | None: ...
