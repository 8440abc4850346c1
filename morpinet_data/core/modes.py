"""The string modes of the evaluation settings, each defined once.

They are :class:`~enum.StrEnum` s: a member equals its string (``EvalProtocol.PUBLISHER ==
"publisher"``), so pipeline files, CLI options and ``metrics.json`` keep the plain words.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["EvalProtocol", "GyroBiasSource", "HeadingFilter"]


class EvalProtocol(StrEnum):
    """How the evaluation compares tracks (see :mod:`morpinet_data.evaluation.evaluate`)."""

    HONEST = "honest"  # every window end, the paper's initialisation, causal options
    PUBLISHER = "publisher"  # the publisher's evaluation, quirk for quirk

    def other(self) -> EvalProtocol:
        """The protocol the report sets beside this one."""
        return EvalProtocol.HONEST if self is EvalProtocol.PUBLISHER else EvalProtocol.PUBLISHER


class HeadingFilter(StrEnum):
    """The attitude filter whose yaw gives the heading."""

    FUSION = "fusion"
    MADGWICK = "madgwick"


class GyroBiasSource(StrEnum):
    """Where the gyro z bias removed before the heading filter comes from."""

    NONE = "none"  # raw gyro
    TRAINING = "training"  # each IMU's bias estimated on the train split
