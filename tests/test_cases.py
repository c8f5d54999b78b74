"""The paper's five cases as data files, and bad case files."""

import numpy as np
import pytest

from capaman_sim.cases import load_case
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


@pytest.mark.parametrize("text,message", [
    ("start_deg = [1, 2]\nend_deg = [1, 2, 3]\nT0 = 1", "'start_deg' must be a list of 3 finite numbers"),
    ("end_deg = [1, 2, 3]\nT0 = 1", "missing key 'start_deg'"),
    ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 0", "'T0' must be a positive duration"),
    ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweights = [-1, 1]", "'weights' must be two non-negative"),
    ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nweights = [0, 0]", "not both zero"),
    ("start_deg = [1, 2, 3]\nend_deg = [1, 2, 3]\nT0 = 1\nequal_legs = [[1, 2]]", "declared equal but their angles differ"),
    ("start_deg = [1, 2, 3", "not valid TOML"),
])
def test_bad_case_files(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(CaseError, match=message):
        load_case(path)
