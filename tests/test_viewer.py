"""The logs seen in a real viewer: fresh logs of ``capaman replay 1`` and ``capaman replay 4``,
opened with the shipped layout in Foxglove Studio 1.48.0's web app in headless chromium by
``scripts/viewer_check.py`` (which says what it checks: the robot drawn after opening, after Play
straight away and after each seek, every plot with data, every panel titled, the timeline's date
and duration, no page errors).

Marked ``viewer``: the default ``python3 -m pytest -q`` leaves it out (a browser, about a minute
a log); ``python3 -m pytest -q -m viewer`` runs it, as CI does in its own step. Without chromium,
Playwright or the app (``scripts/setup.sh`` installs them) it is skipped, except under
``CI=true``, where it fails. Screenshots land in ``out-viewer/`` (git-ignored), the last run's.
"""

import importlib.util
import os
import sys
from pathlib import Path

import pytest

from capaman.cli import main

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.viewer


def _viewer_check():
    spec = importlib.util.spec_from_file_location("viewer_check", ROOT / "scripts" / "viewer_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["viewer_check"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def viewer():
    module = _viewer_check()
    why = module.missing()
    if why:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"the viewer test cannot run under CI: {why}")
        pytest.skip(why)
    return module


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer_logs")
    out = []
    for case in ("1", "4"):
        log = folder / f"case{case}.mcap"
        assert main(["replay", case, "--log", str(log)]) == 0
        out.append(log)
    return out


def test_the_logs_of_cases_1_and_4_read_right_in_foxglove(viewer, logs):
    out = ROOT / "out-viewer"
    checks = viewer.run(logs, out)
    failures = [failure for check in checks for failure in check.failures]
    assert not failures, "\n".join(failures)
    for check, log in zip(checks, logs, strict=True):
        # opened, playing, played, four seeks: each screenshot written and checked
        assert [shot.name for shot in check.shots] == [f"{log.stem}_{step}.png" for step in viewer.STEPS]
        assert all(shot.stat().st_size > 0 for shot in check.shots)
