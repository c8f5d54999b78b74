"""The layering the README states, checked on every module's imports (static, by ``ast``), and on
what importing the analytic core really loads and changes.

* the analytic core (``capaman_sim`` minus its subpackages) imports no other part of this project,
  and of the rest only the standard library, mujoco, numpy and scipy (so none of the heavy
  libraries below); importing it changes no environment variable and loads no heavy library;
* ``capaman_sim.simulation`` imports the core only (and the same libraries);
  ``capaman_sim.recording`` the core and the simulation; no part of ``capaman_sim`` imports
  ``optimize``, ``validate`` or ``capaman``;
* ``optimize`` imports ``capaman_sim``'s analytic core and its simulation (the reference servo whose
  bandwidth bounds the planned motion), never its recording, ``validate`` or ``capaman``;
* ``validate`` may import ``capaman_sim`` and ``optimize``, never ``capaman``;
* ``optimize/gradients.py`` is the only module that imports JAX;
* no two modules of the project import each other, directly or through others (imports inside
  functions included: a cycle there is the same tangle, only deferred to the call).

An import is every ``import``, every ``from ... import`` (each imported name also taken as a
possible submodule: ``from capaman_sim import simulation`` imports ``capaman_sim.simulation``)
and every ``importlib.import_module`` or ``__import__`` of a string literal.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = {
    "foxglove",
    "imageio",
    "imageio_ffmpeg",
    "matplotlib",
    "mcap",
    "pymoo",
    "cma",
    "dask",
    "distributed",
    "pinocchio",
    "jax",
    "jaxlib",
    "threadpoolctl",
    "PIL",
    "tqdm",
    "mcap_protobuf",
}
THIRD_PARTY = {  # layer -> the packages outside the standard library and this project it may import
    "core": {"mujoco", "numpy", "scipy"},
    "simulation": {"mujoco", "numpy", "scipy"},
}
JAX = {"jax", "jaxlib"}
JAX_MODULE = "optimize/gradients.py"
CORE = tuple(sorted(path.stem for path in (ROOT / "capaman_sim").glob("*.py") if path.stem != "__init__"))


def _package(path: Path, root: Path = ROOT) -> str:
    """The package a relative import in ``path`` (a file of the tree at ``root``) is resolved against."""
    package = ".".join(path.relative_to(root).with_suffix("").parts)
    return package if path.name == "__init__.py" else package.rsplit(".", 1)[0]


def _relative(package: str, level: int, module: str | None) -> str:
    base = package.split(".")[: len(package.split(".")) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _literal_import(node: ast.Call) -> str | None:
    """The module named by ``importlib.import_module("...")``, ``import_module("...")`` or
    ``__import__("...")``, or None for any other call."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    if name not in ("import_module", "__import__") or not node.args:
        return None
    first = node.args[0]
    return first.value if isinstance(first, ast.Constant) and isinstance(first.value, str) else None


def imported_modules(path: Path, root: Path = ROOT):
    """Absolute names of the modules a file of the tree at ``root`` imports (relative imports
    resolved; a name imported from a package also as its possible submodule; literal dynamic
    imports included)."""
    package = _package(path, root)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            module = node.module if node.level == 0 else _relative(package, node.level, node.module)
            yield module
            yield from (f"{module}.{alias.name}" for alias in node.names if alias.name != "*")
        elif isinstance(node, ast.Call) and (name := _literal_import(node)) is not None:
            stripped = name.lstrip(".")
            yield _relative(package, len(name) - len(stripped), stripped or None) if name.startswith(".") else name


def layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] == "capaman_sim":
        if len(parts) > 1 and parts[1] in ("simulation", "recording"):
            return parts[1]
        return "core"
    return parts[0]


ALLOWED = {  # layer -> layers of this project it may import
    "core": {"core"},
    "simulation": {"core", "simulation"},
    "recording": {"core", "simulation", "recording"},
    "optimize": {"core", "simulation", "optimize"},
    "validate": {"core", "simulation", "recording", "optimize", "validate"},
    "capaman": {"core", "simulation", "recording", "optimize", "validate", "capaman"},
}
PROJECT = {"capaman_sim", "optimize", "validate", "capaman"}


def project_files():
    for package in sorted(PROJECT):
        yield from sorted((ROOT / package).rglob("*.py"))


def layering_problems(path: Path, root: Path = ROOT) -> list[str]:
    """What in the imports of ``path`` (a file of the tree at ``root``) breaks the layering."""
    name = str(path.relative_to(root))
    own = layer(".".join(path.relative_to(root).with_suffix("").parts))
    problems = []
    for module in imported_modules(path, root):
        top = module.split(".")[0]
        if top in PROJECT:
            if layer(module) not in ALLOWED[own]:
                problems.append(f"{name} ({own}) imports {module}")
        elif own in THIRD_PARTY and top not in sys.stdlib_module_names and top not in THIRD_PARTY[own]:
            problems.append(
                f"{name} ({own}) imports {module}, not one of {sorted(THIRD_PARTY[own])} or the standard library"
            )
        if top in JAX and name != JAX_MODULE:
            problems.append(f"{name} imports {module}: only {JAX_MODULE} imports JAX")
    return problems


def module_name(path: Path, root: Path = ROOT) -> str:
    """The dotted name of the module in ``path`` (a package's ``__init__.py``: the package)."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_cycles(paths, root: Path = ROOT) -> list[list[str]]:
    """The import cycles among the modules in ``paths`` (files of the tree at ``root``): each
    strongly connected component of the graph "module imports module" (every import, at the top
    or inside a function, of a module in ``paths``) with more than one module, or a module that
    imports itself, as its sorted module names (Tarjan's algorithm)."""
    modules = {module_name(path, root): path for path in paths}
    graph = {name: sorted({m for m in imported_modules(path, root) if m in modules}) for name, path in modules.items()}
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for successor in graph[node]:
            if successor not in index:
                visit(successor)
                low[node] = min(low[node], low[successor])
            elif successor in on_stack:
                low[node] = min(low[node], index[successor])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1 or node in graph[node]:
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(cycles)


def test_no_module_imports_one_that_imports_it_back():
    assert import_cycles(list(project_files())) == []


def test_the_cycle_check_sees_a_cycle_made_of_imports_inside_functions(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("def f():\n    from .b import g\n    return g\n")
    (tmp_path / "pkg" / "b.py").write_text("def g():\n    from pkg import c\n    return c\n")
    (tmp_path / "pkg" / "c.py").write_text("import importlib\nA = lambda: importlib.import_module('pkg.a')\n")
    (tmp_path / "pkg" / "d.py").write_text("from . import a\n")  # imports into the cycle, not part of it
    paths = sorted((tmp_path / "pkg").glob("*.py"))
    assert import_cycles(paths, tmp_path) == [["pkg.a", "pkg.b", "pkg.c"]]
    (tmp_path / "pkg" / "c.py").write_text("")
    assert import_cycles(sorted((tmp_path / "pkg").glob("*.py")), tmp_path) == []


MAX_MODULE_LINES = 500  # one job per module: a file over this has grown a second job
MAX_FUNCTION_LINES = 80  # docstring included; a longer function says why in its docstring


def size_problems(path: Path, root: Path = ROOT) -> list[str]:
    """The module ``path`` (a file of the tree at ``root``) if it is over
    :data:`MAX_MODULE_LINES` lines, and each function or method in it over
    :data:`MAX_FUNCTION_LINES` whose docstring does not say why ("longer than 80 lines because")."""
    name = str(path.relative_to(root))
    source = path.read_text()
    problems = [f"{name}: {len(source.splitlines())} lines"] if len(source.splitlines()) > MAX_MODULE_LINES else []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = node.end_lineno - node.lineno + 1
            reason = "longer than 80 lines because" in " ".join((ast.get_docstring(node) or "").lower().split())
            if length > MAX_FUNCTION_LINES and not reason:
                problems.append(f"{name}:{node.lineno} {node.name}: {length} lines")
    return problems


def test_every_module_and_function_keeps_to_its_size():
    assert [problem for path in project_files() for problem in size_problems(path)] == []


def test_the_size_check_sees_a_long_module_and_a_long_function_unless_it_says_why(tmp_path):
    (tmp_path / "pkg").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(79))
    (tmp_path / "pkg" / "short.py").write_text(f"def f():\n{body}")  # 80 lines: allowed
    (tmp_path / "pkg" / "long.py").write_text(f"def g():\n{body}    return x0\n")
    why = '    """Longer than 80 lines because its steps share one state."""\n'
    (tmp_path / "pkg" / "said.py").write_text(f"def h():\n{why}{body}")
    (tmp_path / "pkg" / "big.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1))
    found = {p.name: size_problems(p, tmp_path) for p in sorted((tmp_path / "pkg").glob("*.py"))}
    assert found == {
        "big.py": ["pkg/big.py: 501 lines"],
        "long.py": ["pkg/long.py:1 g: 81 lines"],
        "said.py": [],
        "short.py": [],
    }


@pytest.mark.parametrize("path", list(project_files()), ids=lambda p: str(p.relative_to(ROOT)))
def test_each_module_imports_only_the_layers_below_it(path):
    assert layering_problems(path) == []


def test_the_allow_list_keeps_out_every_heavy_library():
    assert not (HEAVY & set().union(*THIRD_PARTY.values())) and not HEAVY & set(sys.stdlib_module_names)


CHILD = """
import importlib, json, os, sys
heavy = set(json.loads(sys.argv[1]))
before = dict(os.environ)
problems = []
for name in json.loads(sys.argv[2]):
    importlib.import_module(name)
    now = dict(os.environ)
    if now != before:
        changed = sorted(k for k in set(now) | set(before) if now.get(k) != before.get(k))
        problems.append(f"importing {name} changed the environment: {changed}")
        before = now
    loaded = sorted(m for m in sys.modules if m.split('.')[0] in heavy)
    if loaded:
        problems.append(f"importing {name} loaded {loaded}")
        heavy -= {m.split('.')[0] for m in loaded}
print(json.dumps(problems))
"""


def import_problems(modules, root: Path = ROOT) -> list[str]:
    """What importing ``modules``, one after another in a fresh interpreter with the tree at
    ``root`` first on its path, changes in ``os.environ`` or loads of :data:`HEAVY`."""
    import json
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    result = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(sorted(HEAVY)), json.dumps(list(modules))],
        capture_output=True,
        text=True,
        env=env,
        cwd=root,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def test_importing_the_analytic_core_loads_no_heavy_package_and_leaves_the_environment_alone():
    assert len(CORE) >= 14
    assert import_problems([f"capaman_sim.{m}" for m in CORE]) == []
