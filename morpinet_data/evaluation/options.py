"""``evaluate``'s options: the modes checked before any work, and the
:class:`~morpinet_data.dataset.pipeline.EvalConfig` of a pipeline, the options and the
model card (whose gyro-bias calibration is the default under the honest protocol)."""

from __future__ import annotations

from morpinet_data.core.modes import EvalProtocol, GyroBiasSource, HeadingFilter
from morpinet_data.dataset.pipeline import EvalConfig, Pipeline
from morpinet_data.errors import MorpinetError
from morpinet_data.records import JSON

__all__ = ["check_modes", "eval_config"]


def check_modes(heading: str | None, protocol: str | None, gyro_bias: str | None) -> None:
    """``--heading``, ``--protocol`` and ``--gyro-bias``, when given, each one of its modes."""
    if heading is not None and heading not in tuple(HeadingFilter):
        raise MorpinetError(f"--heading {heading!r}: expected fusion or madgwick")
    if protocol is not None and protocol not in tuple(EvalProtocol):
        raise MorpinetError(f"--protocol {protocol!r}: expected honest or publisher")
    if gyro_bias is not None and gyro_bias not in tuple(GyroBiasSource):
        raise MorpinetError(f"--gyro-bias {gyro_bias!r}: expected none or training")


def _card_gyro_bias(pipe: Pipeline, protocol: str | None, card_eval: JSON) -> str | None:
    """The model card's ``evaluation.gyro_bias`` where the pipeline sets none, under the
    honest protocol with a train split; else None."""
    if (
        "gyro_bias" not in pipe.evaluation
        and (protocol or pipe.evaluation.get("protocol", EvalProtocol.HONEST))
        == EvalProtocol.HONEST
        and isinstance(card_eval, dict)
        and pipe.by_split("train")  # the calibration is estimated on the train split
    ):
        card_bias = card_eval.get("gyro_bias")
        return card_bias if isinstance(card_bias, str) else None  # the card's calibration
    return None


def eval_config(
    pipe: Pipeline,
    heading: str | None,
    lookahead: int | None,
    protocol: str | None,
    gyro_bias: str | None,
    card_eval: JSON,
) -> EvalConfig:
    """The pipeline's ``evaluation:`` with the options given (``None``: the pipeline's);
    ``gyro_bias`` defaults to the model card's (``card_eval``: its ``evaluation``).

    Raises:
        MorpinetError: settings the config refuses (naming the pipeline).
    """
    if gyro_bias is None:
        gyro_bias = _card_gyro_bias(pipe, protocol, card_eval)
    try:
        return EvalConfig.from_pipeline(
            pipe.evaluation,
            heading=heading,
            lookahead_windows=lookahead,
            protocol=protocol,
            gyro_bias=gyro_bias,
        )
    except ValueError as exc:
        raise MorpinetError(f"evaluation: {exc}", path=pipe.path) from None
