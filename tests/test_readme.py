"""The README's Python snippets run as they stand, and its quick start is the two commands."""

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def test_the_quick_start_is_the_two_commands_first():
    text = README.read_text()
    first = re.search(r"```bash\n(.*?)```", text, re.S).group(1).splitlines()
    assert [line.split("#")[0].strip() for line in first] == [
        "bash scripts/setup.sh && capaman reproduce",
        "bash scripts/setup.sh && python3 -m pytest -q",
    ]


def test_the_python_snippets_run(tmp_path, monkeypatch, capsys):
    """Every ```python block, in order, in one namespace (a later block uses the earlier ones'
    names), in a scratch folder for the files they write."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "readme"}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
    printed = capsys.readouterr().out.splitlines()
    # the verdict printed passes, and its figure is the one the log the snippet wrote gives back
    # (read from the MCAP file, as `capaman play` reports it)
    from validate.log_metrics import log_start_window, recorded_torque_agreement
    from validate.verdict import TOLERANCES

    passed, figure = printed[1].split()
    recorded = namespace["recorded"]
    assert passed == "True" and 0 < float(figure) <= TOLERANCES["feedback_rms_rel"]
    agreement = recorded_torque_agreement(recorded, log_start_window(recorded))
    assert agreement["rms_rel_sim_vs_analytic"] == pytest.approx(float(figure), rel=1e-12, abs=0)
    assert printed[2] == "['case3.png']" and (tmp_path / "case3.png").is_file() and (tmp_path / "case3.mcap").is_file()
    assert printed[3].endswith(" 0.0")
    assert namespace["tau_sim"].shape == (len(namespace["t"]), 3)
