"""Markdown tables of a ``make bench`` run, from its ``bench.json`` (``bench/run.py``).

Two tables: every figure that has a target (measured, target, met), then every other
figure the run recorded (flattened: ``section / key``), under a line naming the tool
version and the machine. Without a ``bench.json`` the text says that no bench has
run yet; no figure is ever written by hand.

As a script: ``python scripts/bench_table.py [BENCH_JSON] [--out FILE]`` (default
``build/bench/bench.json``; prints the Markdown, or writes it to FILE).

As a MkDocs hook (``hooks:`` in mkdocs.yml): a page holding the line
``<!-- bench-table -->`` gets the tables of ``$MORPINET_BENCH_JSON`` (default
``build/bench/bench.json`` beside mkdocs.yml) in its place when the site is built.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "build" / "bench" / "bench.json"
MARKER = "<!-- bench-table -->"
NO_RUN = (
    "No bench run yet: `make bench` writes `build/bench/bench.json`; rebuild the docs after it."
)
_TARGET = re.compile(r"^(?:(?P<key>[a-z0-9_]+) )?(?P<op><=|>=|<|>) *(?P<num>[0-9.eE+-]+)\s*$")


def fmt(value: object) -> str:
    """A figure as the tables print it: 4 significant digits, ranges as ``lo-hi``."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.4g}"
    if (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int | float) for v in value)
    ):
        return f"{fmt(value[0])}-{fmt(value[1])}"
    if isinstance(value, dict) and "median" in value:
        rng = value.get("range")
        return fmt(value["median"]) + (f" (range {fmt(rng)})" if rng is not None else "")
    if isinstance(value, dict):
        return ", ".join(f"{k} {fmt(v)}" for k, v in value.items() if not isinstance(v, dict))
    if value is None:
        return "—"
    return str(value)


def _scalar(value: object, key: str | None) -> float | None:
    """The number a target is checked on: the value, a dict's median, or its ``key*`` entry."""
    if isinstance(value, dict):
        if key is not None:
            hits = [v for k, v in value.items() if k == key or k.startswith(f"{key}_")]
            value = hits[0] if hits else None
        else:
            value = value.get("median")
        if isinstance(value, dict):
            value = value.get("median")
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return None


def met(value: object, target: str) -> str:
    """``yes``/``no`` for a target of the form ``[key] OP NUMBER``; ``—`` for any other."""
    m = _TARGET.match(target.strip())
    if m is None:
        return "—"
    x = _scalar(value, m.group("key"))
    if x is None:
        return "—"
    bound = float(m.group("num"))
    ok = {"<=": x <= bound, ">=": x >= bound, "<": x < bound, ">": x > bound}[m.group("op")]
    return "yes" if ok else "no"


def _flatten(doc: dict[str, Any], prefix: str = "") -> list[tuple[str, object]]:
    rows: list[tuple[str, object]] = []
    for key, value in doc.items():
        name = f"{prefix}{key}"
        if key in ("targets", "machine", "tool_version", "host_steal_pct") and not prefix:
            continue
        if key == "targets":
            continue
        if isinstance(value, dict) and "median" not in value:
            rows += _flatten(value, f"{name} / ")
        elif isinstance(value, list) and not (
            len(value) == 2 and all(isinstance(v, int | float) for v in value)
        ):
            rows.append((name, ", ".join(fmt(v) for v in value)))
        else:
            rows.append((name, value))
    return rows


def _targets(doc: dict[str, Any]) -> list[tuple[str, object, str]]:
    rows = [(k, doc.get(k), t) for k, t in doc.get("targets", {}).items()]
    for section, body in doc.items():
        if isinstance(body, dict) and isinstance(body.get("targets"), dict):
            rows += [(f"{section} / {k}", body.get(k), t) for k, t in body["targets"].items()]
    return rows


def render(doc: dict[str, Any] | None) -> str:
    """The Markdown of one bench run (``None``: no run yet)."""
    if doc is None:
        return NO_RUN + "\n"
    mach = doc.get("machine", {})
    lines = [
        f"Run of morpinet-data {doc.get('tool_version', '?')} on {mach.get('cpus', '?')} CPUs, "
        f"Python {mach.get('python', '?')}, {mach.get('platform', '?')}.",
        "",
        "| figure | measured | target | met |",
        "|---|---|---|---|",
    ]
    for name, value, target in _targets(doc):
        shown = fmt(value) if value is not None else "not run"
        lines.append(f"| `{name}` | {shown} | {target} | {met(value, target)} |")
    steal = doc.get("host_steal_pct") or {}
    if steal:
        lines += ["", "Host steal share per bench (% of CPU time given to other guests):", ""]
        lines.append(", ".join(f"{k} {fmt(v)}" for k, v in steal.items()))
    lines += ["", "| figure | value |", "|---|---|"]
    lines += [f"| `{name}` | {fmt(value)} |" for name, value in _flatten(doc)]
    return "\n".join(lines) + "\n"


def load(path: Path) -> dict[str, Any] | None:
    """A bench.json, or None where there is none."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    doc = json.loads(text)
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a JSON object (bench/run.py's output)")
    return doc


def on_page_markdown(markdown: str, **_: object) -> str:
    """MkDocs hook: the bench tables in place of the marker line."""
    if MARKER not in markdown:
        return markdown
    path = Path(os.environ.get("MORPINET_BENCH_JSON") or DEFAULT)
    return markdown.replace(MARKER, render(load(path)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bench_json", nargs="?", type=Path, default=DEFAULT)
    ap.add_argument("--out", type=Path, help="write the Markdown here instead of stdout")
    args = ap.parse_args()
    text = render(load(args.bench_json))
    if args.out:
        args.out.write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
