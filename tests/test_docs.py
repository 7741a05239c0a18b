"""Every fenced code block of README.md and docs/ runs as written.

A page's ``python`` blocks run in order as one script, its ``bash`` blocks as bash scripts
(``set -e``; this environment's ``pneugym`` and ``python`` first on PATH), both in an empty
folder outside the clone, so the shipped files must be found by the names the docs use. A
``toml`` block is checked as what it is (a configuration, a network or a robot file); the
comment ``<!-- docs-test: file NAME -->`` before it also writes it as NAME for the page's
scripts (an ``xml`` block, an MJCF model, is written so and never run alone).
``<!-- docs-test: slow -->`` puts a block behind ``pytest -m slow`` (trainings, full
benchmarks); ``<!-- docs-test: skip: REASON -->`` leaves one out, with the reason.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARK = re.compile(r"<!--\s*docs-test:\s*(slow|skip|file)\b:?\s*(.*?)\s*-->")
LANGUAGES = ("python", "bash", "toml")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int          # of the opening fence, 1-based
    language: str
    text: str
    mark: str          # "", "slow", "skip" or "file"
    argument: str      # the file name of "file", the reason of "skip"


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of ``page`` with their marks (a mark is the line before a fence)."""
    lines = page.read_text().split("\n")
    out, i = [], 0
    while i < len(lines):
        fence = re.match(r"^```(\w*)\s*$", lines[i])
        if not fence:
            i += 1
            continue
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        mark = MARK.match(lines[i - 1].strip()) if i else None
        if fence.group(1):
            out.append(Block(page, i + 1, fence.group(1), "\n".join(lines[i + 1:end]) + "\n",
                             mark.group(1) if mark else "", mark.group(2) if mark else ""))
        i = end + 1
    return out


ALL = [b for page in PAGES for b in blocks(page)]


def _name(block: Block) -> str:
    return f"{block.page.relative_to(ROOT)}:{block.line}"


def _env() -> dict:
    bin_dir = str(Path(sys.executable).parent)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PATH=bin_dir + os.pathsep + env.get("PATH", ""), MUJOCO_GL=env.get("MUJOCO_GL", "egl"),
               OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    return env


def _bash(text: str) -> str:
    """A docs bash block as a script of this checkout: ``python train/X.py`` runs the clone's
    script (the folder it runs in is not the clone)."""
    return "set -euo pipefail\n" + re.sub(r"\bpython (train/\w+\.py)", rf"python {ROOT}/\1", text)


def _run(argv, cwd, timeout):
    proc = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{argv[:2]}\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"


def _write_files(page: Path, folder: Path) -> None:
    for b in blocks(page):
        if b.mark == "file":
            (folder / b.argument).write_text(b.text)


def _check(block: Block, folder: Path, timeout: int) -> None:
    _write_files(block.page, folder)
    if block.language == "bash":
        _run(["bash", "-c", _bash(block.text)], folder, timeout)
    elif block.language == "toml":
        _check_toml(block, folder)
    else:  # the page's python blocks up to this one, in order: later ones build on earlier
        page = [b for b in blocks(block.page) if b.language == "python" and b.mark not in ("skip",)]
        script = "\n".join(b.text for b in page if b.line <= block.line)
        _run([sys.executable, "-c", script], folder, timeout)


def _check_toml(block: Block, folder: Path) -> None:
    """A network file loads and validates; a robot file builds its environment; a
    configuration file builds its PneuConfig."""
    from pneugym.envs.settings import config_from_settings, load_settings
    from pneugym.network import load_network

    path = folder / (block.argument if block.mark == "file" else "block.toml")
    path.write_text(block.text)
    if "[[drive]]" in block.text:
        from pneugym.envs.robot import RobotEnv

        RobotEnv(robot=path).close()
    elif "[[components]]" in block.text:
        load_network(path)
    else:
        config_from_settings(load_settings(path))


def _cases(slow: bool):
    for b in ALL:
        if b.language not in LANGUAGES or b.mark == "skip":
            continue
        if (b.mark == "slow") == slow:
            # a page's python blocks run as one script: test its last block only
            if b.language == "python" and any(o.page == b.page and o.language == "python" and o.line > b.line
                                              and o.mark not in ("skip", "slow") for o in ALL):
                continue
            yield pytest.param(b, id=_name(b))


def test_every_block_is_tested_or_skipped_with_a_reason():
    for b in ALL:
        assert b.language in LANGUAGES + ("text", "console", "xml"), f"{_name(b)}: no test runs ```{b.language}"
        assert b.language != "xml" or b.mark == "file", f"{_name(b)}: an xml block is a 'file' for the page"
        assert b.mark != "skip" or b.argument, f"{_name(b)}: a skipped block says why"
        assert b.mark != "file" or b.language in ("toml", "xml"), f"{_name(b)}: 'file' marks a toml or xml block"


@pytest.mark.parametrize("block", list(_cases(slow=False)))
def test_docs_block_runs(block, tmp_path):
    _check(block, tmp_path, timeout=600)


@pytest.mark.slow
@pytest.mark.parametrize("block", list(_cases(slow=True)))
def test_slow_docs_block_runs(block, tmp_path):
    _check(block, tmp_path, timeout=4 * 3600)
