"""Topic discovery: which topics of a bag are its IMUs (id -> topic) and its GNSS topic,
by type or as named (``--imu ID=TOPIC``, ``--gnss TOPIC``)."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from morpinet_data.errors import InputFormatError
from morpinet_data.ingest.ros2.bag import IMU_TYPE, NAVSATFIX_TYPE, SENTENCE_TYPE, BagTopics

__all__ = ["choose_gnss", "choose_imus", "imu_ids"]


def imu_ids(topics: Sequence[str]) -> list[str]:
    """IMU ids of ``topics``: each topic's last number when all differ, else 1, 2, ..."""
    nums = [re.findall(r"\d+", t) for t in topics]
    ids = [n[-1] if n else "" for n in nums]
    if all(ids) and len(set(ids)) == len(ids):
        return ids
    return [str(i + 1) for i in range(len(topics))]


def choose_imus(bag: BagTopics, named: Mapping[str, str] | None) -> dict[str, str]:
    """IMU id -> topic: ``named`` (each checked to be an Imu topic), else every Imu topic."""
    if named:
        for imu_id, topic in named.items():
            if topic not in bag.types:
                have = ", ".join(bag.of_type(IMU_TYPE)) or "none"
                raise InputFormatError(
                    bag.path, None, f"--imu {imu_id}={topic}: no such topic (Imu topics: {have})"
                )
            if bag.types[topic] != IMU_TYPE:
                raise InputFormatError(
                    bag.path, None, f"{topic}: type {bag.types[topic]}, expected {IMU_TYPE}"
                )
        return dict(named)
    topics = bag.of_type(IMU_TYPE)
    if not topics:
        found = ", ".join(f"{t} ({m})" for t, m in sorted(bag.types.items())) or "no topics"
        raise InputFormatError(bag.path, None, f"no {IMU_TYPE} topic (found: {found})")
    return dict(zip(imu_ids(topics), topics, strict=True))


def choose_gnss(bag: BagTopics, named: str | None) -> str:
    """The GNSS topic: ``named``, else the one NavSatFix topic, else the one Sentence topic."""
    if named is not None:
        if named not in bag.types:
            have = ", ".join(bag.of_type(NAVSATFIX_TYPE) + bag.of_type(SENTENCE_TYPE)) or "none"
            raise InputFormatError(
                bag.path, None, f"--gnss {named}: no such topic (GNSS topics: {have})"
            )
        if bag.types[named] not in (NAVSATFIX_TYPE, SENTENCE_TYPE):
            raise InputFormatError(
                bag.path,
                None,
                f"{named}: type {bag.types[named]}, expected {NAVSATFIX_TYPE} or {SENTENCE_TYPE}",
            )
        return named
    for kind in (NAVSATFIX_TYPE, SENTENCE_TYPE):
        topics = bag.of_type(kind)
        if len(topics) > 1:
            raise InputFormatError(
                bag.path, None, f"several {kind} topics ({', '.join(topics)}): name one with --gnss"
            )
        if topics:
            return topics[0]
    raise InputFormatError(
        bag.path,
        None,
        f"no GNSS topic ({NAVSATFIX_TYPE} or {SENTENCE_TYPE}): ingest needs the positions "
        "that sync aligns the IMU clock to and that windows takes the ground truth from",
    )
