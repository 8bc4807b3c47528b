"""JSON Schema of every message and the generated part of docs/bus.md.

``docs/bus.md`` holds, between the markers ``<!-- generated:begin -->`` and
``<!-- generated:end -->``, exactly :func:`bus_markdown`; a test fails when they differ, so the doc
and the types cannot drift apart. Regenerate with ``cormorant config --bus-doc``.
"""

from __future__ import annotations

import json
import typing
from typing import Any

from pydantic import BaseModel

from cormorant.msgs.types import MESSAGE_TYPES, Message

BEGIN = "<!-- generated:begin -->"
END = "<!-- generated:end -->"


def json_schema(msg_type: type[Message]) -> dict[str, Any]:
    schema = msg_type.model_json_schema()
    schema["$id"] = f"cormorant/{msg_type.key}"
    return schema


def json_schema_bytes(msg_type: type[Message]) -> bytes:
    return json.dumps(json_schema(msg_type), sort_keys=True).encode()


def _type_name(ann: Any) -> str:
    text = str(ann)
    for prefix in ("typing.", "<class '", "'>"):
        text = text.replace(prefix, "")
    return text.replace("|", "or")


def bus_markdown() -> str:
    lines = ["| key | type | rate |", "| --- | --- | --- |"]
    lines.append("| `cormorant/{dock}/sensor/stereo` | binary stereo pair (below) | 30 Hz |")
    for suffix, t in MESSAGE_TYPES.items():
        lines.append(f"| `cormorant/{{dock}}/{suffix}` | `{t.__name__}` | {t.rate} |")
    lines.append(
        "| `cormorant/{dock}/sim/world/scene` | binary scene frame, simulator only "
        "(`cormorant.sim.scene_codec`) | 30 Hz |"
    )
    lines.append(
        "| `cormorant/{dock}/sim/world/asset/{hash}` | queryable: a texture of the simulated "
        "world as `.npy` bytes | on query |"
    )
    lines.append("| `cormorant/{dock}/alive/{driver}` | liveliness token | — |")
    lines.append("")
    for suffix, t in MESSAGE_TYPES.items():
        doc = (t.__doc__ or "").strip().splitlines()[0]
        lines += [
            f"### `{t.__name__}` — `{suffix}`",
            "",
            doc,
            "",
            "| field | type | meaning |",
            "| --- | --- | --- |",
        ]
        for name, f in t.model_fields.items():
            desc = (f.description or "").replace("|", "\\|")
            req = "" if f.is_required() else " (optional)"
            lines.append(f"| `{name}` | `{_type_name(f.annotation)}`{req} | {desc} |")
        lines.append("")
    for nested in _nested_types():
        doc = (nested.__doc__ or "").strip().splitlines()[0]
        lines += [
            f"### `{nested.__name__}` (inside messages)",
            "",
            doc,
            "",
            "| field | type | meaning |",
        ]
        lines.append("| --- | --- | --- |")
        for name, f in nested.model_fields.items():
            desc = (f.description or "").replace("|", "\\|")
            req = "" if f.is_required() else " (optional)"
            lines.append(f"| `{name}` | `{_type_name(f.annotation)}`{req} | {desc} |")
        lines.append("")
    return "\n".join(lines)


def _nested_types() -> list[type[BaseModel]]:
    """The models that travel inside messages (a list of events, of obstructions), in order of
    first use."""
    out: list[type[BaseModel]] = []
    for t in MESSAGE_TYPES.values():
        for f in t.model_fields.values():
            for arg in typing.get_args(f.annotation) or (f.annotation,):
                if (
                    isinstance(arg, type)
                    and issubclass(arg, BaseModel)
                    and not issubclass(arg, Message)
                    and arg not in out
                ):
                    out.append(arg)
    return out
