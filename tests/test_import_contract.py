"""The package's import contract, part two (part one, the layers, is import-linter's: see the
``[tool.importlinter]`` section of ``pyproject.toml``): no private name crosses a package.

- A private module (``_name.py``) of a subpackage is imported only inside that subpackage;
  ``fusepose._checks`` / ``_compat`` / ``_version``, private to the package as a whole, anywhere.
- A private name (``_name``) is imported only from a module of the same subpackage, never from a
  top-level module: what several packages need gets a public name.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "fusepose").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _package(module: str, modules: dict[str, Path]) -> str:
    """The package a module belongs to: itself if a package, else its parent."""
    is_package = modules[module].name == "__init__.py"
    return module if is_package else module.rpartition(".")[0]


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def violations() -> list[str]:
    modules = _modules()
    found = []
    for importer, path in modules.items():
        where = _package(importer, modules)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            targets: list[tuple[str, list[str]]] = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets.append((node.module, [a.name for a in node.names]))
            elif isinstance(node, ast.Import):
                targets += [(a.name, []) for a in node.names]
            for target, names in targets:
                if not target.startswith("fusepose"):
                    continue
                parts = target.split(".")
                for i, part in enumerate(parts[1:], start=1):
                    owner = ".".join(parts[:i])
                    if _private(part) and owner != "fusepose" and not where.startswith(owner):
                        found.append(f"{path.name}:{node.lineno}: {importer} imports {target}")
                for name in names:
                    if not _private(name):
                        continue
                    full = f"{target}.{name}"
                    if full in modules:  # a private module: the rule above
                        owner = target
                        if owner != "fusepose" and not where.startswith(owner):
                            found.append(f"{path.name}:{node.lineno}: {importer} imports {full}")
                        continue
                    same = target in modules and _package(target, modules) == where
                    if not same or where == "fusepose":
                        found.append(f"{path.name}:{node.lineno}: {importer} imports {full}")
    return found


def test_no_private_name_crosses_a_package():
    assert violations() == []


def test_the_check_catches_a_private_import(tmp_path):
    fake = tmp_path / "fusepose"
    (fake / "fusion").mkdir(parents=True)
    (fake / "kinematics").mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "kinematics" / "__init__.py").write_text("")
    (fake / "kinematics" / "_batch.py").write_text("def _kernel(): pass\n")
    (fake / "fusion" / "__init__.py").write_text("")
    (fake / "fusion" / "kinematic.py").write_text(
        "from fusepose.kinematics._batch import _kernel\nfrom fusepose.kinematics import _batch\n"
    )
    globals()["SRC"], old = tmp_path, SRC
    try:
        found = violations()
    finally:
        globals()["SRC"] = old
    assert len(found) == 3, found
