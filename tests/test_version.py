"""The package's version is declared twice (pyproject for installers, __version__ for users):
they must agree, and CHANGELOG.md must have a section for it."""

import re
import sys
from pathlib import Path

import pneugym

ROOT = Path(__file__).resolve().parents[1]


def test_version_agrees_with_pyproject_and_changelog():
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert meta["project"]["version"] == pneugym.__version__
    assert re.search(rf"^## {re.escape(pneugym.__version__)}\b", (ROOT / "CHANGELOG.md").read_text(), re.M)
