"""Fixtures of the scale tests (see scalefiles.py)."""

from scalefiles import sample_mcaps

__all__ = ["sample_mcaps"]
