"""Output paths of the commands: checked before any work starts, written atomically.

A command that computes for minutes must not lose its results to a bad ``--json`` or
``--out``. :func:`prepare_output` runs first: it refuses an empty name, a name too long for
the file system, a folder where a file is expected (and the reverse), creates missing
parent folders and proves the folder writable by creating and removing a probe file.
:func:`atomic_output` then writes through a temporary file in the same folder that is
renamed onto the target only when the write succeeded, so a full disk or a crash never
leaves a half-written file behind (the old file, if any, stays as it was).

Everything here is standard library only (cheap to import, usable by any layer).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from pneugym.errors import ParameterError

FILE, DIR = "file", "dir"
_PROBE_PREFIX = ".pneugym-probe-"


def _name_max(folder: Path) -> int:
    """Longest file name the file system of ``folder`` (or its nearest existing parent) takes."""
    for p in (folder, *folder.parents):
        if p.exists():
            try:
                return os.pathconf(p, "PC_NAME_MAX")
            except (OSError, ValueError, AttributeError):  # pragma: no cover - not POSIX
                break
    return 255


def _check_names(path: Path, option: str) -> None:
    limit = _name_max(path.parent)
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise ParameterError(f"{option} {str(path)!r}: the name {part[:40]!r}... is "
                                 f"{len(os.fsencode(part))} bytes long; the file system allows "
                                 f"at most {limit}")


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _make_folder(folder: Path, option: str, path: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ParameterError(f"{option} {str(path)!r}: {str(folder)!r} (or a folder above it) "
                             f"is a file, not a folder") from None
    except OSError as exc:
        raise ParameterError(f"{option} {str(path)!r}: cannot create the folder "
                             f"{str(folder)!r}: {_reason(exc)}") from None
    if not folder.is_dir():
        raise ParameterError(f"{option} {str(path)!r}: {str(folder)!r} is not a folder")


def _probe(folder: Path, option: str, path: Path) -> None:
    """Create and remove a file in ``folder``: proves that writing there works now."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=_PROBE_PREFIX)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ParameterError(f"{option} {str(path)!r}: cannot write in {str(folder)!r}: "
                             f"{_reason(exc)}") from None


def prepare_output(path, option: str, kind: str = FILE) -> Path:
    """Check an output ``path`` (a file, or a folder for ``kind="dir"``) before any work.

    Creates missing folders (the folder itself for ``kind="dir"``); ParameterError naming
    ``option`` (e.g. ``"--json"``) and the path for an empty name, a name too long, a folder
    given for a file (or a file for a folder), or a place that cannot be written.
    """
    if kind not in (FILE, DIR):
        raise ValueError(f"kind must be {FILE!r} or {DIR!r}, got {kind!r}")
    if path is None or not str(path).strip():
        what = "a folder" if kind == DIR else "a file name"
        raise ParameterError(f"{option} needs {what}, got {'' if path is None else str(path)!r}")
    p = Path(os.path.expanduser(str(path)))
    _check_names(p, option)
    if kind == FILE:
        if p.is_dir() or str(path).endswith(os.sep):
            raise ParameterError(f"{option} {str(path)!r} is a folder; give a file name")
        folder = p.parent
    else:
        if p.exists() and not p.is_dir():
            raise ParameterError(f"{option} {str(path)!r} is a file; give a folder")
        folder = p
    _make_folder(folder, option, p)
    _probe(folder, option, p)
    return p


#: file types matplotlib writes, by suffix (the plots of every command)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def check_suffix(path, option: str, suffixes=PLOT_SUFFIXES) -> Path:
    """ParameterError unless ``path`` ends in one of ``suffixes`` (case-insensitive)."""
    if not str(path).lower().endswith(tuple(suffixes)):
        raise ParameterError(f"{option} must end in {', '.join(suffixes)}, got {str(path)!r}")
    return Path(path)


def _default_mode() -> int:
    """The permissions a plain open() would give a new file (0666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_output(path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix, so writers that pick the format by
    suffix work); rename it onto ``path`` when the block succeeds, delete it otherwise."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem[:80]}.", suffix=f".part{path.suffix}")
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (flushed to disk before the rename)."""
    path = Path(path)
    with atomic_output(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return path


__all__ = ["DIR", "FILE", "PLOT_SUFFIXES", "atomic_output", "check_suffix", "prepare_output", "write_text"]
