"""The package's layers: each layer imports only earlier ones.

Every ``import`` and ``from ... import`` in every file of the package -- module-level and
function-level alike, relative imports resolved -- is mapped to the top-level part it names
(``pneugym.fluid.stepper`` -> ``fluid``, ``from pneugym import settings`` -> ``settings``), and
no part may import a part of a later layer than its own. Parts of one layer may import each
other (they are one layer); a part missing from :data:`LAYERS` fails the test, so a new
module has to be placed.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pneugym"

#: The layers, lowest first; a part may import its own layer and the ones before it.
LAYERS = (
    ("errors",),
    ("seeds", "resources", "outputs", "zoo", "report"),  # small utilities
    ("settings",),  # the loader: no schema of its own
    ("fluid",),
    ("network",),
    ("mechanics",),
    ("chain",),
    ("video",),
    ("envs",),
    ("control",),
    ("sb3",),
    ("training",),
    ("testing",),  # the stepper checker (tests and the stress benchmark use it)
    ("experiments",),
    ("fit",),
    ("bench",),
    ("commands",),  # argparse lives only here
    ("cli",),
)
LAYER = {part: i for i, parts in enumerate(LAYERS) for part in parts}
#: The package root registers the ids and is the entry point of ``python -m pneugym``: no layer.
ROOT_FILES = ("__init__", "__main__")


def _module_of(path: Path) -> list[str]:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def imported_modules(path: Path):
    """(line, module) of every import in ``path``, anywhere in it; relative ones resolved,
    ``from pneugym import x`` read as ``pneugym.x``."""
    module = _module_of(path)
    package = module if path.name == "__init__.py" else module[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            yield node.lineno, name
            if name == "pneugym":
                for alias in node.names:
                    yield node.lineno, f"pneugym.{alias.name}"


def part_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "pneugym" else None


def edges():
    """(source part, imported part, file, line) of every import between two parts."""
    for path in sorted(PACKAGE.rglob("*.py")):
        module = _module_of(path)
        if len(module) < 2 or module[1] in ROOT_FILES:
            continue  # the package root
        src = module[1]
        for line, name in imported_modules(path):
            dst = part_of(name)
            if dst is not None and dst != src and dst not in ROOT_FILES:
                yield src, dst, path.relative_to(PACKAGE.parent), line


def test_every_part_has_a_layer():
    parts = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.is_file() and p.suffix == ".py") or (p / "__init__.py").is_file()}
    missing = sorted(parts - set(LAYER) - set(ROOT_FILES))
    assert not missing, f"place these parts in LAYERS: {missing}"


def test_each_layer_imports_only_earlier_ones():
    """layer(imported part) <= layer(importing part), for every import in the package."""
    bad = [f"{file}:{line}: {src} (layer {LAYER.get(src)}) imports {dst} (layer {LAYER.get(dst)})"
           for src, dst, file, line in edges() if LAYER.get(dst, -1) > LAYER.get(src, -1)]
    assert not bad, "imports of a later layer:\n" + "\n".join(bad)


def test_the_walk_sees_function_level_and_relative_imports(tmp_path):
    """The reader is not fooled by an import inside a function or a relative one."""
    pkg = tmp_path / "pneugym" / "envs"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from . import x\n")
    f = pkg / "x.py"
    f.write_text("def f():\n    from ..control import pid\n    import pneugym.sb3\n"
                 "    from pneugym import commands\n")
    global PACKAGE
    saved, PACKAGE = PACKAGE, tmp_path / "pneugym"
    try:
        found = {part_of(m) for _, m in imported_modules(f)}
        init = {m for _, m in imported_modules(pkg / "__init__.py")}
    finally:
        PACKAGE = saved
    assert {"control", "sb3", "commands"} <= found
    assert init == {"pneugym.envs"}


def test_argparse_lives_only_in_commands():
    users = sorted(str(path.relative_to(PACKAGE.parent)) for path in PACKAGE.rglob("*.py")
                   if _module_of(path)[1:2] != ["commands"]
                   and any(m == "argparse" for _, m in imported_modules(path)))
    assert not users, users
