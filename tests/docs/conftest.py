"""The documented commands of the slow group run only when asked for.

Blocks marked ``<!-- docs: slow -->`` (the public dataset's paper pipeline, full
training) carry the ``docs_slow`` marker; they are deselected unless the run selects
them by marker (``pytest -m docs_slow``, which ``make test-docs-slow`` does).
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if "docs_slow" in (config.getoption("markexpr", "") or ""):
        return
    slow = [it for it in items if it.get_closest_marker("docs_slow") is not None]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [it for it in items if it.get_closest_marker("docs_slow") is None]
