"""The package's layering: no import cycle anywhere in the package but the allowed ones, and
each layer imports only the layers below it (every import counted, function-level ones too;
see scripts/import_graph.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "import_graph.py"
# The stage packages of this layering (the readers, synth and model are checked apart).
LAYERS = ("core", "mcap", "sync", "nav", "evaluation", "scale")
# The only import cycles the package may have, each a sorted list of its modules.
ALLOWED_CYCLES: list[list[str]] = []  # none: every module cycle fails the test
# Package -> the packages of the project it must not import.
FORBIDDEN = {
    "core": ("mcap", "ingest", "synth", "sync", "dataset", "model", "nav", "evaluation", "scale"),
    "mcap": ("ingest", "synth", "sync", "dataset", "model", "nav", "evaluation", "scale"),
    "sync": ("ingest", "dataset", "model", "nav", "evaluation", "scale"),
    "nav": ("ingest", "sync", "dataset", "evaluation", "scale"),
}


@pytest.fixture(scope="module")
def import_graph():
    spec = importlib.util.spec_from_file_location("import_graph", SCRIPT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["import_graph"] = mod
    spec.loader.exec_module(mod)
    return mod


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_graph_sees_function_level_imports(import_graph):
    g = import_graph.graph()
    assert "morpinet_data.mcap.writer" in g["morpinet_data.mcap.synced"]
    # api imports most stages inside its functions only.
    assert "morpinet_data.evaluation.evaluate" in g["morpinet_data.api"]
    assert import_graph.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [
        ["a", "b", "c"]
    ]


def test_no_import_cycle_in_the_package_but_the_allowed(import_graph):
    found = import_graph.cycles(import_graph.graph())
    assert [c for c in found if c not in ALLOWED_CYCLES] == []


def test_the_rtk_readers_import_their_records_from_a_leaf(import_graph):
    g = import_graph.graph()
    assert g["morpinet_data.ingest.rtk.fixes"] == set()
    readers = [m for m in g if m.startswith("morpinet_data.ingest.rtk.")]
    assert not [m for m in readers if "morpinet_data.ingest.rtk" in g[m]]


def test_no_import_cycle_through_the_stage_packages(import_graph):
    found = import_graph.cycles(import_graph.graph())
    ours = [c for c in found if any(_package(m) in LAYERS for m in c)]
    assert not ours, ours
    # The two knots this layering untied stay untied.
    g = import_graph.graph()
    assert "morpinet_data.dataset.handoff" not in {
        d for m in g if _package(m) == "mcap" for d in g[m]
    }
    assert "morpinet_data.evaluation.evaluate" not in g["morpinet_data.evaluation.stream"]


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_each_layer_imports_only_the_layers_below(import_graph, package):
    g = import_graph.graph()
    bad = sorted(
        f"{m} -> {d}"
        for m, deps in g.items()
        if _package(m) == package
        for d in deps
        if _package(d) in FORBIDDEN[package]
    )
    assert not bad, bad
