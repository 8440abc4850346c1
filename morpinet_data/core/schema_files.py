"""The schemas shipped as package data: JSON Schemas (``morpinet_data/schemas/<name>.json``)
and ROS 2 message definitions (``morpinet_data/schemas/<pkg>/msg/<Type>.msg``).

Kept apart from :mod:`morpinet_data.mcap.contract` so that validating a pipeline or a
record (``plan``, ``records``) reads its schema without importing polars or mcap.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

__all__ = ["load_schema", "msg_bytes", "schema_bytes", "schema_names"]


@cache
def schema_bytes(name: str) -> bytes:
    """The bytes of schema ``name`` (cached: a file's schema record embeds them verbatim)."""
    res = resources.files("morpinet_data").joinpath("schemas", f"{name}.json")
    try:
        return res.read_bytes()
    except OSError as exc:
        raise FileNotFoundError(f"schema {name}: cannot read {res} ({exc.strerror})") from None


@cache
def msg_bytes(name: str) -> bytes:
    """The ``.msg`` text of the ROS 2 message type ``name`` (``pkg/msg/Type``), shipped as
    ``morpinet_data/schemas/pkg/msg/Type.msg`` (a ``ros2msg`` schema record embeds it)."""
    res = resources.files("morpinet_data").joinpath("schemas", f"{name}.msg")
    try:
        return res.read_bytes()
    except OSError as exc:
        raise FileNotFoundError(
            f"message type {name}: cannot read {res} ({exc.strerror})"
        ) from None


def schema_names() -> list[str]:
    """Names of every JSON Schema shipped in the package (``morpinet_data/schemas``), sorted."""
    folder = resources.files("morpinet_data").joinpath("schemas")
    return sorted(
        p.name.removesuffix(".json") for p in folder.iterdir() if p.name.endswith(".json")
    )


def load_schema(name: str) -> dict[str, Any]:
    """The JSON Schema ``morpinet_data/schemas/<name>.json`` (package data) as a dict."""
    doc: dict[str, Any] = json.loads(schema_bytes(name))
    return doc
