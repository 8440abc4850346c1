"""The documented commands of the slow and long groups run only when asked for.

Blocks marked ``<!-- docs: slow -->`` (the public dataset's paper pipeline) carry the
``docs_slow`` marker, blocks marked ``<!-- docs: long -->`` (full training, the
benchmarks) ``docs_long``; each group is deselected unless the run selects it by marker
(``pytest -m docs_slow``: ``make test-docs-slow``; ``-m docs_long``: ``make
test-docs-long``).
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    asked = config.getoption("markexpr", "") or ""
    for group in ("docs_slow", "docs_long"):
        if group in asked:
            continue
        out = [it for it in items if it.get_closest_marker(group) is not None]
        if out:
            config.hook.pytest_deselected(items=out)
            items[:] = [it for it in items if it.get_closest_marker(group) is None]
