"""A pipeline file's YAML side: the document with the position of every value, and
schema problems as lines ``LINE:COL: FIELD: found ..., expected ...``.

:func:`read_yaml_document` parses once and keeps the composed nodes' marks, so every
problem :mod:`morpinet_data.dataset.pipeline` reports names its line and column;
:func:`schema_problems` checks a document against ``schemas/pipeline.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from morpinet_data.errors import PipelineError

__all__ = [
    "Pos",
    "Positions",
    "YamlPath",
    "json_type",
    "locate",
    "read_yaml_document",
    "schema_problems",
]


Pos = tuple[int, int]
"""1-based (line, column)."""
YamlPath = tuple[str | int, ...]
"""Keys and indices from the document's root, e.g. ``("recordings", 3, "split")``."""
Positions = dict[YamlPath, Pos]
"""Where each value (and each key, as ``("key", *path)``) of a document stands."""


def _field(path: YamlPath) -> str:
    """``("recordings", 3, "split")`` -> ``recordings[3].split``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _positions(root: yaml.Node | None) -> tuple[Positions, list[str]]:
    """1-based (line, col) of every value, and of every key (``("key", *path)``), of
    the composed document ``root``.

    Also returns the mapping keys given twice (YAML keeps the last silently), as
    problems.
    """
    pos: Positions = {}
    dups: list[str] = []

    def walk(node: yaml.Node, path: YamlPath, depth: int) -> None:
        pos.setdefault(path, (node.start_mark.line + 1, node.start_mark.column + 1))
        if depth > 64:
            return
        if isinstance(node, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in node.value:
                key = str(k.value) if isinstance(k, yaml.ScalarNode) else repr(k.value)[:40]
                mark = (k.start_mark.line + 1, k.start_mark.column + 1)
                if key in seen:
                    dups.append(f"{mark[0]}:{mark[1]}: {_field((*path, key))}: key given twice")
                seen.add(key)
                pos.setdefault(("key", *path, key), mark)
                walk(v, (*path, key), depth + 1)
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                walk(v, (*path, i), depth + 1)

    if root is not None:
        walk(root, (), 0)
    return pos, dups


def locate(pos: Positions, path: YamlPath, key: bool = False) -> str:
    """``LINE:COL: `` of ``path`` (of its key with ``key``), else of the nearest parent."""
    if key and ("key", *path) in pos:
        line, col = pos[("key", *path)]
        return f"{line}:{col}: "
    p = tuple(str(x) if not isinstance(x, int) else x for x in path)
    while p not in pos and p:
        p = p[:-1]
    if p in pos:
        line, col = pos[p]
        return f"{line}:{col}: "
    return ""


def json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    if value is None:
        return "nothing (null)"
    return f"a {type(value).__name__}"


_EXPECT = {
    "integer": "an integer",
    "number": "a number",
    "string": "a string",
    "boolean": "a boolean (true or false)",
    "object": "a mapping",
    "array": "a list",
}
_BOUNDS = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}


def _short(value: Any) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _schema_problem(err: Any, pos: Positions) -> str:
    """One line ``LINE:COL: FIELD: found ..., expected ...`` for a jsonschema error."""
    path: YamlPath = tuple(str(p) if not isinstance(p, int) else p for p in err.absolute_path)
    v, value, arg = err.validator, err.instance, err.validator_value
    leaf = str(path[-1]) if path and isinstance(path[-1], str) else "value"
    name = _field(path)
    if v == "additionalProperties":
        props = err.schema.get("properties", {})
        extra = [str(k) for k in value if k not in props]
        where = locate(pos, (*path, extra[0]), key=True) if extra else locate(pos, path)
        keys = ", ".join(repr(k) for k in extra)
        head = f"{name}: " if path else ""
        return f"{where}{head}unknown key {keys} (expected one of {', '.join(sorted(props))})"
    where = locate(pos, path)
    if v == "required":
        missing = [k for k in arg if k not in value]
        return f"{where}{name}: missing required key {', '.join(map(repr, missing))}"
    if v == "type":
        want = " or ".join(_EXPECT.get(t, t) for t in ([arg] if isinstance(arg, str) else arg))
        hint = ""
        if isinstance(value, str) and "number" in str(arg):
            try:
                float(value)
                hint = " (YAML reads 1e-6 as text: write 1.0e-6)"
            except ValueError:
                pass
        if isinstance(value, float) and "integer" in str(arg) and value.is_integer():
            hint = f" (write {int(value)}, without a decimal point)"
        return f"{where}{name}: found {json_type(value)} {_short(value)}, expected {want}{hint}"
    if v == "enum":
        opts = ", ".join(str(o) for o in arg)
        return f"{where}{name}: unknown {leaf} {_short(value)} (expected one of {opts})"
    if v == "const":
        why = err.schema.get("description", "")
        return f"{where}{name}: found {_short(value)}, expected {arg!r}" + (
            f": {why}" if why else ""
        )
    if v in _BOUNDS:
        return f"{where}{name}: found {_short(value)}, expected a value {_BOUNDS[v]} {arg}"
    if v == "pattern":
        return f"{where}{name}: found {_short(value)}, expected text matching {arg}"
    if v in ("minItems", "minProperties"):
        return f"{where}{name}: found {len(value)} entries, expected at least {arg}"
    if v == "minLength":
        return f"{where}{name}: found an empty string, expected a non-empty one"
    return f"{where}{name}: {' '.join(str(err.message).split())}"


def _validator() -> Any:
    """Draft 2020-12 validator of ``schemas/pipeline.json``; an integer must be an int.

    (JSON Schema counts 24.0 as an integer; Python code indexing with it does not.)
    """
    import jsonschema

    from morpinet_data.core.schema_files import load_schema

    base = jsonschema.Draft202012Validator
    checker = base.TYPE_CHECKER.redefine(
        "integer", lambda _c, x: isinstance(x, int) and not isinstance(x, bool)
    )
    cls = jsonschema.validators.extend(base, type_checker=checker)
    return cls(load_schema("pipeline"))


_PRIORITY = {"type": 0, "additionalProperties": 1, "required": 1, "enum": 2, "const": 2}


def schema_problems(doc: Any, pos: Positions) -> list[str]:
    """Every schema problem, one per field (the most telling one), in file order."""
    best: dict[YamlPath, Any] = {}
    for err in _validator().iter_errors(doc):
        key: YamlPath = tuple(err.absolute_path)
        if err.validator in ("additionalProperties", "required"):
            key = (*key, f"#{err.validator}")
        prev = best.get(key)
        if prev is None or _PRIORITY.get(err.validator, 3) < _PRIORITY.get(prev.validator, 3):
            best[key] = err
    items = []
    for e in best.values():
        p = tuple(str(x) if not isinstance(x, int) else x for x in e.absolute_path)
        items.append((pos.get(p, (0, 0)), _schema_problem(e, pos)))
    return [text for _, text in sorted(items, key=lambda t: t[0])]


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that keeps a timestamp which is no real date or time as its text
    (``2024-13-01``), so the field's own check names its line, column and value."""


def _timestamp(loader: _Loader, node: yaml.ScalarNode) -> Any:
    try:
        return loader.construct_yaml_timestamp(node)
    except (ValueError, OverflowError):
        return str(node.value)


_Loader.add_constructor("tag:yaml.org,2002:timestamp", _timestamp)


def read_yaml_document(path: Path) -> tuple[bytes, Any, Positions, list[str]]:
    """The file's bytes, its document, positions and duplicated-key problems.

    Raises:
        PipelineError: the file cannot be read, is not UTF-8 or not YAML (with line
            and column where the parser gives them).
    """
    try:
        raw_text = path.read_bytes()
    except OSError as exc:
        raise PipelineError(path, [f"cannot read ({exc.strerror})"]) from None
    try:
        text = raw_text.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw_text[: exc.start].count(b"\n") + 1
        col = exc.start - (raw_text.rfind(b"\n", 0, exc.start) + 1) + 1
        raise PipelineError(
            path,
            [f"{line}:{col}: found byte 0x{raw_text[exc.start]:02x}, expected UTF-8 text"],
        ) from None
    try:
        # Parsed once: the positions come from the composed nodes, the document is
        # constructed from the same nodes (what yaml.safe_load does after composing).
        loader = _Loader(text)
        try:
            root = loader.get_single_node()
            pos, dups = _positions(root)
            doc = loader.construct_document(root) if root is not None else None
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{mark.line + 1}:{mark.column + 1}: " if mark is not None else ""
        what = " ".join(f"{exc.context or ''} {exc.problem or ''}".split()) or "syntax error"
        raise PipelineError(path, [f"{where}not valid YAML: {what}"]) from None
    except yaml.YAMLError as exc:
        raise PipelineError(path, [f"not valid YAML: {' '.join(str(exc).split())}"]) from None
    except (RecursionError, ValueError, TypeError, OverflowError) as exc:
        # PyYAML's constructors raise these on odd scalars (e.g. a timestamp out of range).
        raise PipelineError(
            path, [f"not valid YAML: {type(exc).__name__}: {' '.join(str(exc).split())[:120]}"]
        ) from None
    return raw_text, doc, pos, dups
