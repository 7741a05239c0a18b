"""The files pneugym ships inside the package, found the same way in a clone and in a wheel.

``pneugym/data/`` holds them (the clone's top-level ``models/``, ``train/models/`` and
``train/configs/`` are links to its folders):

* ``models/`` -- the MuJoCo chain template ``chain.xml`` and the example actuator and
  network files (``fig4_actuator.toml``, ``network_manifold.toml``, ...);
* ``agents/`` -- the trained agents (``bendreach_ppo.zip`` and its ``.env.json``, ...);
* ``train_configs/`` -- the training configs that made them (``bendreach_ppo.json``, ...).

A command that takes a file also takes the name of a shipped one (``--config
fig4_actuator.toml``, ``--network network_manifold.toml``, ``--policy bendreach_ppo``):
:func:`resolve` tries the path first, then the shipped file of that name.
"""

from __future__ import annotations

from pathlib import Path

from pneugym.errors import ParameterError

DATA_DIR = Path(__file__).resolve().parent / "data"
#: kind -> folder of DATA_DIR
KINDS = {"model": "models", "agent": "agents", "train_config": "train_configs"}
#: the clone's folders of each kind, as the docs write them (``models/fig4_actuator.toml``)
CLONE_FOLDERS = {"model": "models", "agent": "train/models", "train_config": "train/configs"}


def folder(kind: str) -> Path:
    """The folder of the shipped files of ``kind`` (model, agent, train_config)."""
    if kind not in KINDS:
        raise ParameterError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return DATA_DIR / KINDS[kind]


def shipped(kind: str, name: str) -> Path:
    """The shipped file ``name`` of ``kind`` (``"model", "chain.xml"``); an error lists them
    when there is none."""
    path = folder(kind) / name
    if not path.is_file():
        have = ", ".join(sorted(p.name for p in folder(kind).iterdir() if p.is_file()))
        raise ParameterError(f"pneugym ships no {kind} file {name!r} (it ships: {have})")
    return path


def resolve(path, kind: str, suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` as given when it exists; else, for a bare name or the clone's path of a
    shipped file (``models/fig4_actuator.toml`` outside the clone), the shipped ``kind``
    file of that name (tried with each of ``suffixes`` appended too); else ``path`` itself,
    so that the caller's own error for a missing file names what the user typed."""
    base, given = folder(kind), Path(path)
    if given.exists() or given.parent.as_posix() not in (".", CLONE_FOLDERS[kind]):
        return given
    for name in (given.name, *(given.name + s for s in suffixes)):
        candidate = base / name
        if candidate.is_file():
            return candidate
    return given


def shipped_names(kind: str, suffix: str) -> list[str]:
    """The names (without ``suffix``) of the shipped ``kind`` files ending in ``suffix``."""
    return sorted(p.name[: -len(suffix)] for p in folder(kind).glob(f"*{suffix}"))
