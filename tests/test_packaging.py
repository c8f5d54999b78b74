"""The package installs like any other: what a wheel ships (``pyproject.toml``'s packages and
package data) covers every module and data file the package reads, and an installed package
finds the model it ships, not a checkout's. ``scripts/check_wheel.sh`` (run by ``.ci/run``)
builds the real wheel, installs it into a fresh venv and runs the command from an empty folder;
these are the fast checks of the same properties."""

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
TOP_LEVEL = ("capaman_sim", "capaman", "optimize", "validate")


def package_dir(package: str) -> Path:
    """The folder setuptools takes ``package`` from (its package-dir mapping, else its dotted path)."""
    mapped = SETUPTOOLS.get("package-dir", {}).get(package)
    return ROOT / (mapped if mapped is not None else package.replace(".", "/"))


def test_every_package_of_the_tree_is_in_the_wheel():
    found = {
        ".".join(init.parent.relative_to(ROOT).parts) for top in TOP_LEVEL for init in (ROOT / top).rglob("__init__.py")
    }
    listed = set(SETUPTOOLS["packages"])
    assert found - listed == set(), "packages a wheel would leave out (add them to [tool.setuptools] packages)"
    assert all(package_dir(p).is_dir() for p in listed)


def test_the_wheel_ships_the_model_and_every_case_file():
    data = SETUPTOOLS["package-data"]
    shipped = {
        path
        for package, patterns in data.items()
        for pattern in patterns
        for path in package_dir(package).glob(pattern)
    }
    assert (ROOT / "models" / "capaman.xml") in shipped
    assert package_dir("capaman_sim.models") == ROOT / "models"
    cases = sorted((ROOT / "capaman_sim" / "cases").iterdir())
    assert len(cases) >= 6 and set(cases) <= shipped
    # nothing else the package reads sits beside its modules unshipped
    for package in SETUPTOOLS["packages"]:
        for path in package_dir(package).iterdir():
            if path.is_file() and path.suffix != ".py":
                assert path in shipped, f"{path.relative_to(ROOT)} is not package data"


def _default_model_in(site: Path, cwd: Path) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("CAPAMAN_MODEL", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)
    script = "import capaman_sim.model as m; print(m.default_model_path())"
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=cwd, check=True
    )
    return result.stdout.strip()


def test_an_installed_package_finds_the_model_inside_itself_and_a_checkout_its_models_folder(tmp_path):
    # the layout a wheel installs: capaman_sim/ with capaman_sim/models/capaman.xml, no models/ beside it
    site = tmp_path / "site-packages"
    shutil.copytree(ROOT / "capaman_sim", site / "capaman_sim", ignore=shutil.ignore_patterns("__pycache__"))
    (site / "capaman_sim" / "models").mkdir()
    shutil.copy(ROOT / "models" / "capaman.xml", site / "capaman_sim" / "models")
    elsewhere = tmp_path / "empty"
    elsewhere.mkdir()
    assert _default_model_in(site, elsewhere) == str(site / "capaman_sim" / "models" / "capaman.xml")
    # a checkout (or an editable install) has no capaman_sim/models/: its models/ folder is the model
    shutil.rmtree(site / "capaman_sim" / "models")
    (site / "models").mkdir()
    shutil.copy(ROOT / "models" / "capaman.xml", site / "models")
    assert _default_model_in(site, elsewhere) == str(site / "models" / "capaman.xml")
