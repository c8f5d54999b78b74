"""Dependencies point one way: capaman_sim knows nothing of optimize, validate or the command."""

import ast
from pathlib import Path

import capaman_sim


def imported_modules(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def test_capaman_sim_imports_neither_optimize_nor_validate_nor_the_cli():
    root = Path(capaman_sim.__file__).parent
    for path in root.rglob("*.py"):
        for module in imported_modules(path):
            assert module.split(".")[0] not in {"optimize", "validate", "capaman"}, f"{path.name} imports {module}"
