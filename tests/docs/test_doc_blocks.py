"""Every documented command runs: the shell and Python blocks of README.md and docs/.

Each page gets one working folder, a copy of the checkout's inputs (Makefile,
pipelines/, data/sample, models/, foxglove/, ...) with the public dataset at
``../shared/datasets/morpinet-public`` beside it, as in a clone; its blocks run there
in page order, as a reader runs them, so a page's later blocks reuse what its earlier
ones built. Shell blocks run in bash (``set -euo pipefail``) with the repository's
venv first on PATH and ``BUILD`` set to the folder's ``build/``; Python blocks run
with the venv's interpreter. The package imported is the checkout's (the editable
install), never a copy.

Markers (see ``fences.py``): ``skip (reason)`` is not run, ``slow`` only by
``make test-docs-slow`` (``pytest -m docs_slow``), ``long`` only by ``make test-docs-long``
(``pytest -m docs_long``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import fences
import pytest

REPO = Path(__file__).resolve().parents[2]
# What a page's working folder copies from the checkout (the package and the tests are
# linked, not copied: the venv's editable install imports the checkout's own).
COPIED = [
    "Makefile",
    "pyproject.toml",
    "README.md",
    "pipelines",
    "data",
    "models",
    "foxglove",
    "scripts",
    "bench",
    "constraints",
    "docs",
    "mkdocs.yml",
    "CHANGELOG.md",
    "CONTRIBUTING.md",
    "CITATION.cff",
    "LICENSE",
]
FAST_TIMEOUT_S = 600
SLOW_TIMEOUT_S = 3 * 3600
_MAKE_ENV = ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES", "MAKE_TERMOUT", "MAKE_TERMERR")

BLOCKS = [b for b in fences.all_blocks(REPO) if b.mode in ("run", "slow", "long", "file")]


def _data_root() -> Path:
    env = os.environ.get("MORPINET_DATA")
    return Path(env) if env else REPO.parent / "shared" / "datasets" / "morpinet-public"


def _venv_shim(root: Path) -> Path:
    """A venv folder whose contents link to the running venv, with fresh make stamps:
    the Makefile's ``.venv`` rules see an installed, compiled environment and never
    reinstall (which would point the editable install at the copy)."""
    venv = Path(sys.prefix)
    if not (venv / "pyvenv.cfg").is_file():
        pytest.skip("the doc blocks run with the repository's venv (make venv)")
    shim = root / ".venv"
    shim.mkdir()
    for entry in venv.iterdir():
        if not entry.name.startswith("."):
            (shim / entry.name).symlink_to(entry)
    for stamp in (".installed", ".compiled", ".docs-installed"):
        (shim / stamp).touch()
    return shim


@pytest.fixture(scope="session")
def workdir_for(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Path]:
    """The working folder of a page, made on its first block."""
    made: dict[str, Path] = {}

    def get(page: str) -> Path:
        if page not in made:
            root = tmp_path_factory.mktemp(page.replace("/", "_").replace(".md", ""))
            work = root / "main"
            work.mkdir()
            for name in COPIED:
                src = REPO / name
                if src.is_dir():
                    shutil.copytree(src, work / name, symlinks=True)
                elif src.is_file():
                    shutil.copy2(src, work / name)
            (work / "schemas").symlink_to(REPO / "morpinet_data" / "schemas")
            # The package and the tests as links to the checkout's own (what the editable
            # install imports): `make lint` checks them under their real names.
            for name in ("morpinet_data", "tests"):
                (work / name).symlink_to(REPO / name)
            _venv_shim(work)
            data = _data_root()
            if data.is_dir():
                (root / "shared" / "datasets").mkdir(parents=True)
                (root / "shared" / "datasets" / "morpinet-public").symlink_to(data.resolve())
            made[page] = work
        return made[page]

    return get


def _env(work: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in _MAKE_ENV}
    env["PATH"] = f"{work / '.venv' / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["BUILD"] = str(work / "build")
    env["VIRTUAL_ENV"] = str(work / ".venv")
    return env


def _params() -> list[object]:
    out = []
    for b in BLOCKS:
        marks = {"slow": [pytest.mark.docs_slow], "long": [pytest.mark.docs_long]}.get(b.mode, [])
        out.append(pytest.param(b, id=f"{b.id}-{b.mode}", marks=marks))
    return out


@pytest.mark.parametrize("block", _params())
def test_documented_block_runs(block: fences.Block, workdir_for: Callable[[str], Path]) -> None:
    """The block exits 0 in its page's working folder (a ``file`` block is written there)."""
    work = workdir_for(block.page)
    if block.mode == "file":
        target = work / block.path
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(block.code, encoding="utf-8")
        assert target.read_text(encoding="utf-8") == block.code
        return
    for module in block.needs:
        pytest.importorskip(module, reason=f"{block.page} needs {module} (an optional extra)")
    if block.mode in ("slow", "long") and not _data_root().is_dir():
        pytest.skip(f"needs the public dataset at {_data_root()}")
    timeout = SLOW_TIMEOUT_S if block.mode in ("slow", "long") else FAST_TIMEOUT_S
    script = block.script()
    if block.lang == "python":
        path = work.parent / f"block_{block.line}.py"
        path.write_text(script, encoding="utf-8")
        cmd = [str(work / ".venv" / "bin" / "python"), str(path)]
    else:
        cmd = ["bash", "-c", "set -euo pipefail\n" + script]
    proc = subprocess.run(
        cmd,
        cwd=work,
        env=_env(work),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert proc.returncode == 0, (
        f"{block.id} ({block.lang}) exited {proc.returncode} in {work}\n"
        f"--- block\n{script}--- output (last 4000 characters)\n{proc.stdout[-4000:]}"
    )


def test_every_page_has_its_commands_found() -> None:
    """The parser sees the README's quick start and the tutorial's chain (a change of
    fence style that hid them from the runner would show here)."""
    by_page: dict[str, list[fences.Block]] = {}
    for b in fences.all_blocks(REPO):
        by_page.setdefault(b.page, []).append(b)
    readme = [b.script() for b in by_page["README.md"] if b.mode == "run"]
    assert any("make evaluate" in s for s in readme)
    tutorial = "".join(b.script() for b in by_page["docs/tutorial.md"] if b.mode == "run")
    for verb in ("ingest", "sync", "windows", "train", "evaluate"):
        assert f"morpinet-data {verb}" in tutorial, verb
    assert all(b.reason for b in fences.all_blocks(REPO) if b.mode == "skip")
