"""The ``tf.train.Example`` message, defined here so that reading it needs no TensorFlow.

The schema is TensorFlow's ``example.proto`` / ``feature.proto`` (package
``tensorflow``): Example{features} -> Features{map<string, Feature>} -> Feature{oneof
bytes_list | float_list | int64_list}. Built once with ``descriptor_pb2`` and the upb
message factory.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_F = descriptor_pb2.FieldDescriptorProto


def _file() -> descriptor_pb2.FileDescriptorProto:
    f = descriptor_pb2.FileDescriptorProto(
        name="womd_tools/tf_example.proto", package="tensorflow", syntax="proto3"
    )

    def message(name: str, *fields: tuple[str, int, int, int, str]) -> Any:
        m = f.message_type.add(name=name)
        for field_name, number, kind, label, type_name in fields:
            field = m.field.add(name=field_name, number=number, type=kind, label=label)
            if type_name:
                field.type_name = type_name
        return m

    repeated, optional = _F.LABEL_REPEATED, _F.LABEL_OPTIONAL
    message("BytesList", ("value", 1, _F.TYPE_BYTES, repeated, ""))
    message("FloatList", ("value", 1, _F.TYPE_FLOAT, repeated, ""))
    message("Int64List", ("value", 1, _F.TYPE_INT64, repeated, ""))
    feature = message(
        "Feature",
        ("bytes_list", 1, _F.TYPE_MESSAGE, optional, ".tensorflow.BytesList"),
        ("float_list", 2, _F.TYPE_MESSAGE, optional, ".tensorflow.FloatList"),
        ("int64_list", 3, _F.TYPE_MESSAGE, optional, ".tensorflow.Int64List"),
    )
    feature.oneof_decl.add(name="kind")
    for field in feature.field:
        field.oneof_index = 0
    features = message(
        "Features",
        ("feature", 1, _F.TYPE_MESSAGE, repeated, ".tensorflow.Features.FeatureEntry"),
    )
    entry = features.nested_type.add(name="FeatureEntry")
    entry.field.add(name="key", number=1, type=_F.TYPE_STRING, label=optional)
    entry.field.add(
        name="value",
        number=2,
        type=_F.TYPE_MESSAGE,
        label=optional,
        type_name=".tensorflow.Feature",
    )
    entry.options.map_entry = True
    message("Example", ("features", 1, _F.TYPE_MESSAGE, optional, ".tensorflow.Features"))
    return f


@cache
def example_class() -> Any:
    """The generated ``tensorflow.Example`` message class (in a private descriptor pool)."""
    pool = descriptor_pool.DescriptorPool()
    pool.Add(_file())
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("tensorflow.Example"))
