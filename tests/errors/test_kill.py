"""SIGKILL mid-write: nothing partial at the output, nothing hidden after the rerun.

For ingest, sync (with its report), windows and train, on real inputs (the
sample; the public gain crops for windows/train): a clean run (in-process) gives
the reference bytes; then the same command runs in a child process, killed with
SIGKILL the moment a hidden temporary file (or staging folder) of its output
appears (for train also once at half the clean run's time: mid-training). After
each kill the output folder holds nothing or complete files, never a partial
one; the rerun then finishes, leaves no hidden file anywhere in the output
folder and writes the same bytes as the clean run (``model.json`` apart from its
``training_seconds``, a wall-clock measurement).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from realfiles import SAMPLE_INGEST, Real, run_cli

from morpinet_data.paths import CHECKPOINT, CHECKPOINT_META


def _cli(args: list[object]) -> list[str]:
    return [sys.executable, "-m", "morpinet_data.cli.app", *[str(a) for a in args]]


def _hidden(root: Path) -> list[str]:
    out = []
    for dirpath, dirs, names in os.walk(root):
        out += [os.path.join(dirpath, n) for n in [*dirs, *names] if n.startswith(".")]
    return out


def _snapshot(root: Path) -> dict[str, bytes]:
    snap = {}
    for dirpath, _dirs, names in os.walk(root):
        for n in names:
            p = Path(dirpath) / n
            data = p.read_bytes()
            if n == "model.json":
                card = json.loads(data)
                card.pop("training_seconds", None)
                data = json.dumps(card, sort_keys=True).encode()
            snap[str(p.relative_to(root))] = data
    return snap


def _run(args: list[object]) -> float:
    """A full run, in-process (the killed runs are child processes)."""
    t0 = time.monotonic()
    r = run_cli(*args)
    assert r.exit_code == 0, r.stderr
    return time.monotonic() - t0


def _killed(args: list[object], watch: Path, after_s: float | None) -> bool:
    """Run ``args``; SIGKILL it when a hidden file shows under ``watch`` (or after
    ``after_s``). Returns whether a hidden temporary existed at the kill.

    The child runs at a lower priority (nice 10): on 2 busy cores (training's two batch
    parts) the watcher then wakes when it should, instead of missing a temporary that
    exists for a few milliseconds (a checkpoint being written)."""
    p = subprocess.Popen(
        _cli(args),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=lambda: os.nice(10),
    )
    t0 = time.monotonic()
    caught = False
    try:
        while p.poll() is None and time.monotonic() - t0 < 600:
            if after_s is None:
                if watch.exists() and _hidden(watch):
                    os.kill(p.pid, signal.SIGKILL)
                    caught = True
                    break
            elif time.monotonic() - t0 >= after_s:
                caught = bool(watch.exists() and _hidden(watch))
                os.kill(p.pid, signal.SIGKILL)
                break
            time.sleep(0.001)
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    return caught


def _complete_checkpoint(folder: Path) -> None:
    """A training checkpoint left by a kill is whole: ``checkpoint.pt`` loads, and a
    ``checkpoint.json`` beside it names exactly its bytes (sha256)."""
    import torch

    from morpinet_data.records import Checkpoint

    pt = folder / CHECKPOINT
    assert pt.is_file(), f"{folder / CHECKPOINT_META} without {CHECKPOINT}"
    torch.load(pt, map_location="cpu", weights_only=True)
    meta = folder / CHECKPOINT_META
    if meta.exists():
        digest = hashlib.sha256(pt.read_bytes()).hexdigest()
        assert Checkpoint.read(meta).checkpoint_sha256 == digest, "checkpoint pair out of step"


def _kill_and_rerun(
    args: list[object],
    out_dir: Path,
    outputs: list[str],
    points: list[float | None],
    resumable: str | None = None,
) -> None:
    """Clean run, then for each kill point: kill, check, rerun, compare.

    ``resumable``: the folder (relative to ``out_dir``) where a killed run may leave a
    training checkpoint, which a finished run removes: it must then be whole
    (:func:`_complete_checkpoint`); every other file must be the clean run's.
    """
    clean_s = _run(args)
    reference = _snapshot(out_dir)
    assert set(outputs) <= set(reference), sorted(reference)
    resume_files = (
        {f"{resumable}/{CHECKPOINT}", f"{resumable}/{CHECKPOINT_META}"} if resumable else set()
    )
    caught = 0
    for point in points:
        shutil.rmtree(out_dir)
        out_dir.mkdir()
        caught += _killed(args, out_dir, None if point is None else point * clean_s)
        after_kill = _snapshot(out_dir)
        for name, data in after_kill.items():
            if any(part.startswith(".") for part in Path(name).parts):
                continue
            if name in resume_files and name not in reference:
                _complete_checkpoint(out_dir / Path(name).parent)
            else:
                assert reference.get(name) == data, f"partial {name} after SIGKILL"
        _run(args)
        assert _hidden(out_dir) == [], _hidden(out_dir)
        assert _snapshot(out_dir) == reference
    assert caught >= 1, "no kill landed while a temporary file existed"


def test_sigkill_ingest(tmp_path: Path) -> None:
    out = tmp_path / "raw"
    out.mkdir()
    args: list[object] = ["ingest", *SAMPLE_INGEST, "--out", out / "g.mcap"]
    _kill_and_rerun(args, out, ["g.mcap"], [None])


def test_sigkill_sync(tmp_path: Path, real: Real) -> None:
    out = tmp_path / "synced"
    out.mkdir()
    args: list[object] = [
        "sync",
        real.raw_mcap,
        "--out",
        out / "g.mcap",
        "--report",
        out / "g.json",
    ]
    _kill_and_rerun(args, out, ["g.mcap", "g.json"], [None])


def _mini_inputs(real: Real, tmp_path: Path) -> tuple[Path, Path]:
    if real.mini_build is None or real.mini_pipeline is None:
        pytest.skip("public MoRPINet dataset not found")
    build = tmp_path / "build"
    shutil.copytree(real.mini_build / "mcap", build / "mcap")
    shutil.copytree(real.mini_build / "datasets", build / "datasets")
    return real.mini_pipeline, build


def test_sigkill_windows(tmp_path: Path, real: Real) -> None:
    pipe, build = _mini_inputs(real, tmp_path)
    out = tmp_path / "ds"
    out.mkdir()
    args: list[object] = [
        "windows",
        pipe,
        "--data",
        real.data_root,
        "--build",
        build,
        "--out",
        out / "mini",
    ]
    _kill_and_rerun(args, out, ["mini/dataset.json"], [None])


def test_sigkill_train(tmp_path: Path, real: Real) -> None:
    pipe, build = _mini_inputs(real, tmp_path)
    out = tmp_path / "models"
    out.mkdir()
    args: list[object] = ["train", pipe, "--build", build, "--out", out / "mini"]
    _kill_and_rerun(
        args,
        out,
        ["mini/weights.pt", "mini/model.json", "mini/curve.png"],
        # Killed at the first temporary twice: its temporaries (a checkpoint each epoch)
        # live for milliseconds, so one watch may see none before the run ends.
        [None, 0.5, None],
        resumable="mini",
    )
