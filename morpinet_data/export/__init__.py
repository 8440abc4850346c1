"""Exports of this project's MCAP files to other ecosystems (``export-bag``: ROS 2)."""

from __future__ import annotations

from morpinet_data.export.bag import BagExport, export_bag

__all__ = ["BagExport", "export_bag"]
