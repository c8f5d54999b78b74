"""The layering the README states, checked on every module's imports (static, by ``ast``), and on
what importing the analytic core really loads.

* the analytic core (``capaman_sim`` minus its subpackages) imports no other package of this
  project and none of the heavy libraries below, and sets no environment variable;
* ``capaman_sim.simulation`` imports the core only; ``capaman_sim.recording`` the core and the
  simulation; no part of ``capaman_sim`` imports ``optimize``, ``validate`` or ``capaman``;
* ``optimize`` imports ``capaman_sim``'s analytic core only, never ``validate`` or ``capaman``;
* ``validate`` may import ``capaman_sim`` and ``optimize``, never ``capaman``.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
HEAVY = {"foxglove", "imageio", "imageio_ffmpeg", "matplotlib", "mcap", "pymoo", "cma", "dask", "distributed",
         "pinocchio", "jax", "jaxlib", "numba", "llvmlite", "threadpoolctl", "PIL", "tqdm", "mcap_protobuf"}
CORE = ("arrays", "model", "kinematics", "trajectory", "dynamics", "energy", "cases", "evaluation", "errors", "versions",
        "limits", "fileio", "calibration", "calibration_report")


def imported_modules(path: Path):
    """Absolute names of the modules a file imports (relative imports resolved)."""
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if path.name != "__init__.py":
        package = package.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.module
            else:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                yield ".".join(base + ([node.module] if node.module else []))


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
    "optimize": {"core", "optimize"},
    "validate": {"core", "simulation", "recording", "optimize", "validate"},
    "capaman": {"core", "simulation", "recording", "optimize", "validate", "capaman"},
}
PROJECT = {"capaman_sim", "optimize", "validate", "capaman"}


def project_files():
    for package in sorted(PROJECT):
        yield from sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", list(project_files()), ids=lambda p: str(p.relative_to(ROOT)))
def test_each_module_imports_only_the_layers_below_it(path):
    own = layer(".".join(path.relative_to(ROOT).with_suffix("").parts))
    for module in imported_modules(path):
        if module.split(".")[0] in PROJECT:
            assert layer(module) in ALLOWED[own], f"{path.relative_to(ROOT)} ({own}) imports {module}"
        if own == "core":
            assert module.split(".")[0] not in HEAVY, f"{path.relative_to(ROOT)} imports {module}"


def test_importing_the_analytic_core_loads_no_heavy_package_and_leaves_the_environment_alone():
    code = ("import os, sys; import " + ", ".join(f"capaman_sim.{m}" for m in CORE) +
            "; heavy = sorted(m for m in sys.modules if m.split('.')[0] in %r); "
            "print(heavy, os.environ.get('MUJOCO_GL'))" % (HEAVY,))
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[] None"
