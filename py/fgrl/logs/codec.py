"""Any of the project's LCM messages: recognised by fingerprint, turned into JSON and JSON Schema.

An LCM message starts with its type's 8-byte fingerprint, so one table of the
generated classes decodes whatever a channel carries, without knowing the
channel's naming rules (a renamed prefix or a bridged robot decodes the same).
"""

from __future__ import annotations

import base64
import math
import struct
from functools import cache
from typing import Any

from fgrl.transport import msgs

SELF_TEST_CHANNEL = "LCM_SELF_TEST"  # LCM publishes a probe here when a bus opens; not a project message
_INTEGERS = {"int8_t", "int16_t", "int32_t", "int64_t"}
_NUMBERS = {"float", "double"}


class DecodeError(ValueError):
    """The bytes are not a well-formed message of any of the project's types."""


@cache
def message_types() -> dict[bytes, type]:
    """Packed fingerprint -> generated class, for every struct in lcmtypes/."""
    return {getattr(msgs, name)._get_packed_fingerprint(): getattr(msgs, name) for name in msgs.__all__}


def _type_by_name(name: str) -> type:
    return getattr(msgs, name.rsplit(".", 1)[-1])


def decode(data: bytes) -> Any:
    """The message in `data`; DecodeError when its type is unknown or its bytes are malformed."""
    cls = message_types().get(bytes(data[:8]))
    if cls is None:
        raise DecodeError("unknown message type (fingerprint matches none of lcmtypes/)")
    try:
        return cls.decode(data)
    except (ValueError, struct.error, UnicodeDecodeError, IndexError, OverflowError, MemoryError) as exc:
        raise DecodeError(f"malformed {cls.__name__}: {exc}") from exc


def type_name(msg_or_cls: Any) -> str:
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    return f"{cls.__module__.split('.')[0]}.{cls.__name__}"  # fgrl_msgs.laser_scan_t


def _json_value(value: Any) -> Any:
    if isinstance(value, bytes | bytearray):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, float):
        return value if math.isfinite(value) else None  # JSON has no NaN or infinity
    if isinstance(value, list | tuple):
        return [_json_value(v) for v in value]
    if hasattr(value, "__slots__"):
        return to_dict(value)
    return value


def to_dict(msg: Any, *, omit: frozenset[str] = frozenset()) -> dict[str, Any]:
    """A decoded message as plain JSON values (bytes as base64, non-finite floats as null)."""
    return {name: _json_value(getattr(msg, name)) for name in msg.__slots__ if name not in omit}


def _field_schema(typename: str, dims: list | None) -> dict[str, Any]:
    if typename == "byte" and dims:
        return {"type": "string", "contentEncoding": "base64"}
    if typename in _INTEGERS:
        item: dict[str, Any] = {"type": "integer"}
    elif typename in _NUMBERS:
        item = {"type": ["number", "null"]}
    elif typename == "string":
        item = {"type": "string"}
    elif typename == "boolean":
        item = {"type": "boolean"}
    else:
        item = json_schema(_type_by_name(typename))
    for _ in dims or ():
        item = {"type": "array", "items": item}
    return item


def json_schema(cls: type, *, omit: frozenset[str] = frozenset()) -> dict[str, Any]:
    """A JSON Schema of what to_dict() makes of `cls`, from the generated class's own field table."""
    properties = {
        name: _field_schema(typename, dims)
        for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True)
        if name not in omit
    }
    return {"title": type_name(cls), "type": "object", "properties": properties}
