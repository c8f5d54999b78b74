"""The paper's five cases as data files, and bad case files."""

import re
import warnings

import numpy as np
import pytest

from capaman_sim.cases import CASE_DIR, load_case
from capaman_sim.errors import CaseError

# docs/cases.md: legs, ranges (deg), K1/K2, T0 of the paper's section 6
PAPER = {
    1: ([50, 50, 50], [130, 130, 130], (0.8, 0.2), 0.3, 684.65),
    2: ([50, 60, 50], [120, 90, 120], (0.8, 0.2), 0.3, 433.88),
    3: ([80, 60, 50], [100, 130, 120], (0.8, 0.2), 0.3, 572.15),
    4: ([50, 50, 50], [130, 130, 130], (0.2, 0.8), 1.0, 154.06),
    5: ([50, 60, 50], [120, 90, 120], (0.2, 0.8), 1.0, 96.33),
}


@pytest.mark.parametrize("number", sorted(PAPER))
def test_case_files_hold_the_papers_cases(number):
    start, end, weights, T0, E0 = PAPER[number]
    case = load_case(number)
    np.testing.assert_allclose(np.degrees(case.start), start)
    np.testing.assert_allclose(np.degrees(case.end), end)
    assert case.weights == weights and case.T0 == T0 and case.paper["E0"] == E0
    assert load_case(f"case{number}").source == load_case(str(number)).source


def test_equal_leg_groups():
    assert load_case(1).equal_legs == ((1, 2, 3),)
    assert load_case(2).equal_legs == ((1, 3),)
    assert load_case(3).equal_legs == ()


def test_unknown_case():
    with pytest.raises(CaseError, match="unknown case 6"):
        load_case(6)
    with pytest.raises(CaseError, match="not a case number 1-5, case3_fitted nor a case file"):
        load_case("nonsense")


@pytest.mark.parametrize(
    "text,message",
    [
        (
            "start_deg = [1, 2]\nend_deg = [1, 2, 3]\nT0 = 1",
            "'start_deg' must be a list of 3 angles in degrees within +-360",
        ),
        ("end_deg = [1, 2, 3]\nT0 = 1", "missing key 'start_deg'"),
        ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 0", "'T0' must be a positive duration"),
        ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweights = [-1, 1]", "'weights' must be two non-negative"),
        ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweights = [0, 0]", "not both zero"),
        (
            "start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nequal_legs = [[1, 2]]",
            "declared equal but their angles differ",
        ),
        ("start_deg = [1, 2, 3", "not valid TOML"),
        (
            "start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweigths = [0.2, 0.8]",
            "unknown key 'weigths' (a case file holds number, title, start_deg, end_deg, "
            "equal_legs, weights, T0, paper, "
            "limits, max_accel_deg, max_jerk_deg, torque_limit, servo_error)",
        ),
        ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\n[paper]\nE_0 = 5.0", "[paper] unknown key 'E_0'"),
        ("start_deg = [1, 1, 3]\nend_deg = [1, 1, 3]\nT0 = 1\nequal_legs = [[]]", "non-empty lists of leg numbers 1-3"),
        ("start_deg = [1, 1, 3]\nend_deg = [1, 1, 3]\nT0 = 1\nequal_legs = [[true, 2]]", "lists of leg numbers 1-3"),
        ("start_deg = [1, 1, 1]\nend_deg = [1, 1, 1]\nT0 = 1\nequal_legs = [[1, 2], [2, 3]]", "names a leg twice"),
        ("start_deg = [1, 1, 1]\nend_deg = [1, 1, 1]\nT0 = 1\nequal_legs = [[1, 1]]", "names a leg twice"),
        (
            "start_deg = [1e300, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1",
            "3 angles in degrees within +-360, got [1e+300, 2, 3]",
        ),
        ("start_deg = [1, 2, 3]\nend_deg = [1, 2, -361]\nT0 = 1", "'end_deg' must be a list of 3 angles in degrees"),
        (
            "start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweights = [1e308, 1e308]",
            "a weight = 1e+308 is outside the limit 0..1,000,000",
        ),
    ],
)
def test_bad_case_files(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused before any arithmetic overflows
        with pytest.raises(CaseError, match=re.escape(message)):
            load_case(path)


def test_a_case_file_may_not_pass_for_one_of_the_packages_cases(tmp_path):
    """Results are named by the case's key (case<N>, else the file's stem): a file numbered 3, or
    named case1.toml, with another motion would write and compare its results as the paper's."""
    text = (CASE_DIR / "case1.toml").read_text()
    numbered = tmp_path / "mine.toml"
    numbered.write_text(text.replace("number = 1", "number = 3"))
    with pytest.raises(
        CaseError,
        match=r"its key 'case3' is this package's case3 but its 'start_deg' differs "
        r"\(\[50.0, 50.0, 50.0\], not \[80.0, 60.0, 50.0\]\).*another 'number'",
    ):
        load_case(numbered)
    named = tmp_path / "case1.toml"
    named.write_text(text.replace("number = 1\n", "").replace("T0 = 0.3", "T0 = 0.4"))
    with pytest.raises(CaseError, match=r"its key 'case1' .* its 'T0' differs \(0.4, not 0.3\).*rename the file"):
        load_case(named)
    weights = tmp_path / "heavy.toml"
    weights.write_text(text.replace("weights = [0.8, 0.2]", "weights = [0.5, 0.5]"))
    with pytest.raises(CaseError, match="its 'weights' differs"):
        load_case(weights)
    # the same case under another title, or the package's own file by its path, is the case
    copy = tmp_path / "copy.toml"
    copy.write_text(text.replace('title = "equal legs, energy priority"', 'title = "my copy"'))
    assert load_case(copy).key == "case1" and load_case(copy).file == str(copy)
    assert load_case(CASE_DIR / "case3_fitted.toml").key == "case3_fitted"
    assert load_case(1).file == str(CASE_DIR / "case1.toml")
