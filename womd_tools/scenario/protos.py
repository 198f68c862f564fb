"""Lazy access to the official WOMD protos, with a clear message when they are missing."""

from __future__ import annotations

from functools import cache
from types import ModuleType

from womd_tools.errors import MissingDependencyError

INSTALL_HINT = (
    "the Scenario protos come from the official Waymo wheel, installed without its pins: "
    "pip install --no-deps 'waymo-open-dataset-tf-2-12-0==1.6.7'"
)


@cache
def scenario_pb2() -> ModuleType:
    """``waymo_open_dataset.protos.scenario_pb2``, checked to run on the upb backend."""
    from google.protobuf.internal import api_implementation

    if api_implementation.Type() != "upb":
        raise MissingDependencyError(
            f"protobuf runs on its {api_implementation.Type()!r} backend, which is about 200x "
            "slower than upb; install a protobuf>=4.21 wheel and unset "
            "PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION"
        )
    try:
        from waymo_open_dataset.protos import scenario_pb2 as module
    except ImportError as err:
        raise MissingDependencyError(f"cannot import scenario_pb2 ({err}); {INSTALL_HINT}") from err
    return module  # type: ignore[no-any-return]
