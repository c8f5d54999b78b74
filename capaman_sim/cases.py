"""The paper's five cases (section 6) and case files in general.

A case file is TOML with angles in degrees (the only place besides the command line where degrees
appear); :class:`Case` holds them in radians. See ``capaman_sim/cases/case1.toml`` for the keys and
``docs/cases.md`` for the five cases.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import CapamanError, CaseError
from .limits import check_limit, is_finite_number
from .trajectory import (
    DEFAULT_POINTS,
    DEFAULT_REST,
    CubicBSplineTrajectory,
    check_rest,
    rest_accel_control_points,
    rest_to_rest_points,
)

CASE_DIR = Path(__file__).resolve().parent / "cases"
CASE_NUMBERS = (1, 2, 3, 4, 5)
PACKAGED_CASES = ("case3_fitted",)  # case files of this package loaded by name: case 3 with fitted directions
PAPER_FIGURES = ("E0", "T_opt", "E_opt")  # the [paper] table of a case file, in the paper's units
# of a case file; the last five set the limits the optimisers honour (optimize.limits)
CASE_KEYS = (
    "number",
    "title",
    "start_deg",
    "end_deg",
    "equal_legs",
    "weights",
    "T0",
    "paper",
    "limits",
    "max_accel_deg",
    "max_jerk_deg",
    "torque_limit",
    "servo_error",
)
MAX_TITLE_CHARS = 200  # a case's title is printed on the terminal and in reports
MAX_ANGLE_DEG = 360.0  # |angle| in a case file: a crank angle is one turn at most (the workspace is far smaller)


@dataclass(frozen=True, eq=False)
class Case:
    """One trajectory-planning case: start and end crank angles (rad, (3,)), weights (K1, K2),
    initial duration T0 (s), groups of legs that move identically (1-based), and the paper's
    reported figures (``paper``: E0, T_opt, E_opt, in the paper's own units)."""

    number: int | None
    title: str
    start: np.ndarray
    end: np.ndarray
    weights: tuple
    T0: float
    equal_legs: tuple = ()
    paper: dict = field(default_factory=dict)
    source: str = ""
    definition: dict = field(default_factory=dict, repr=False)  # the case file's keys, as given (degrees)
    file: str | None = None  # the case file it was read from; None for a definition a result carries

    @property
    def key(self) -> str:
        """The case's one stable name, used in every file name and key: ``case<N>`` for a
        numbered case, else the case file's stem."""
        return f"case{self.number}" if self.number is not None else Path(self.source).stem

    @property
    def name(self) -> str:
        """The name shown to people: ``case <N>``, else the case file's stem."""
        return f"case {self.number}" if self.number is not None else Path(self.source).stem

    @property
    def fingerprint(self) -> tuple:
        """What decides the case's initial trajectory: start and end angles (rad) and T0 (s)."""
        return (tuple(self.start.tolist()), tuple(self.end.tolist()), self.T0)

    @property
    def lower(self) -> np.ndarray:
        """alpha_k^l of eq. (13): the smaller of start and end angle of each leg (rad)."""
        return np.minimum(self.start, self.end)

    @property
    def upper(self) -> np.ndarray:
        """alpha_k^u of eq. (13) (rad)."""
        return np.maximum(self.start, self.end)

    def to_dict(self) -> dict:
        """The case as the keys of a case file (angles in degrees): what a result carries so that it
        can be evaluated and replayed back without the file (:func:`case_from_dict` reads it)."""
        if self.definition:
            return json.loads(json.dumps(self.definition))  # a deep copy
        document = {
            "title": self.title,
            "start_deg": np.degrees(self.start).tolist(),
            "end_deg": np.degrees(self.end).tolist(),
            "weights": list(self.weights),
            "T0": self.T0,
            "equal_legs": [list(g) for g in self.equal_legs],
            "paper": dict(self.paper),
        }
        if self.number is not None:
            document["number"] = self.number
        return document

    @property
    def paper_optimum(self) -> dict | None:
        """The paper's E0, T_opt and E_opt of this case, or None unless all three are given."""
        return dict(self.paper) if all(k in self.paper for k in PAPER_FIGURES) else None

    def initial_trajectory(
        self, n_points: int = DEFAULT_POINTS, duration: float | None = None, rest: str = DEFAULT_REST
    ):
        """The initial trajectory, duration T0 unless given. With ``rest="velocity"`` (the paper's):
        each leg follows the cubic polynomial rest-to-rest profile start + (end - start)(3 s^2 -
        2 s^3), s = t / T, interpolated by the B-spline at N_p points (exact: the spline space
        contains the cubic). With ``rest="accel"``: the spline of
        :func:`~capaman_sim.trajectory.rest_accel_control_points`, zero end rates and
        accelerations, near the quintic profile. E0 and T0 of eq. 13 always belong to the first."""
        duration = self.T0 if duration is None else duration
        if check_rest(rest) == "accel":
            return CubicBSplineTrajectory(rest_accel_control_points(self.start, self.end, n_points), duration)
        return CubicBSplineTrajectory.from_points(rest_to_rest_points(self.start, self.end, n_points), duration)


def _vector(data: dict, key: str, where: str) -> np.ndarray:
    if key not in data:
        raise CaseError(f"{where}: missing key '{key}'")
    value = data[key]
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(is_finite_number(x) and abs(x) <= MAX_ANGLE_DEG for x in value)
    ):
        raise CaseError(
            f"{where}: '{key}' must be a list of 3 angles in degrees within +-{MAX_ANGLE_DEG:g}, got {repr(value)[:80]}"
        )
    return np.radians(np.array(value, dtype=float))


def _leg_groups(data: dict, where: str) -> list:
    """The ``equal_legs`` groups: lists of distinct leg numbers 1-3, no leg in two groups."""
    groups = data.get("equal_legs", [])
    if not isinstance(groups, list) or not all(
        isinstance(g, list) and g and all(isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= 3 for k in g)
        for g in groups
    ):
        raise CaseError(
            f"{where}: 'equal_legs' must be a list of non-empty lists of leg numbers 1-3, got {repr(groups)[:80]}"
        )
    legs = [k for g in groups for k in g]
    if len(set(legs)) != len(legs):
        raise CaseError(
            f"{where}: 'equal_legs' names a leg twice, got {groups!r}: legs that move together "
            "form one group, such as [[1, 2, 3]]"
        )
    return groups


def _limit_keys(data: dict, where: str) -> dict:
    """The limit keys of a case file, checked: ``limits`` "model" or "none", ``max_accel_deg``
    (deg/s^2), ``max_jerk_deg`` (deg/s^3) and ``torque_limit`` (N m) positive numbers or "inf"."""
    out = {}
    if "limits" in data:
        if data["limits"] not in ("model", "none"):
            raise CaseError(f'{where}: \'limits\' must be "model" or "none", got {repr(data["limits"])[:40]}')
        out["limits"] = data["limits"]
    for key in ("max_accel_deg", "max_jerk_deg", "torque_limit", "servo_error"):
        if key in data:
            value = data[key]
            if value == "inf":
                value = float("inf")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise CaseError(f"{where}: '{key}' must be a positive number or \"inf\", got {repr(value)[:40]}")
            out[key] = value if np.isfinite(value) else "inf"
    return out


def case_from_dict(data: dict, source: str = "") -> Case:
    """Validate a parsed case file and build its :class:`Case`. A case whose key is one of this
    package's cases (``case1`` .. ``case5``, ``case3_fitted``) must be that case: results are named
    by the key, so another definition under it would pass for the paper's."""
    where = f"case file {source}" if source else "case"
    unknown = [key for key in data if key not in CASE_KEYS]
    if unknown:
        raise CaseError(f"{where}: unknown key '{str(unknown[0])[:40]}' (a case file holds {', '.join(CASE_KEYS)})")
    start, end = _vector(data, "start_deg", where), _vector(data, "end_deg", where)
    weights = data.get("weights", [0.8, 0.2])
    if (
        not isinstance(weights, list)
        or len(weights) != 2
        or not all(is_finite_number(w) and w >= 0 for w in weights)
        or sum(weights) == 0
    ):
        raise CaseError(f"{where}: 'weights' must be two non-negative numbers, not both zero, got {repr(weights)[:80]}")
    try:
        for w in weights:
            check_limit("weights", w, f"{where}: a weight")
    except CapamanError as exc:
        raise CaseError(str(exc)) from None
    T0 = data.get("T0")
    if not is_finite_number(T0) or T0 <= 0:
        raise CaseError(f"{where}: 'T0' must be a positive duration in seconds, got {repr(T0)[:60]}")
    try:
        check_limit("T", T0, f"{where}: 'T0'")
    except CapamanError as exc:
        raise CaseError(str(exc)) from None
    groups = _leg_groups(data, where)
    for group in groups:
        idx = [k - 1 for k in group]
        if np.ptp(start[idx]) > 0 or np.ptp(end[idx]) > 0:
            raise CaseError(f"{where}: legs {group} are declared equal but their angles differ")
    number = data.get("number")
    if number is not None and not (isinstance(number, int) and not isinstance(number, bool) and 0 <= number < 10**9):
        raise CaseError(f"{where}: 'number' must be a non-negative integer, got {repr(number)[:60]}")
    paper = data.get("paper", {})
    if not isinstance(paper, dict):
        raise CaseError(f"{where}: [paper] must be a table")
    for name, value in paper.items():
        if name not in PAPER_FIGURES:
            raise CaseError(f"{where}: [paper] unknown key '{str(name)[:40]}' (it holds {', '.join(PAPER_FIGURES)})")
        if not is_finite_number(value) or value <= 0:
            raise CaseError(f"{where}: [paper] {name} must be a positive number, got {repr(value)[:60]}")
    title = data.get("title", "")
    if not isinstance(title, str) or len(title) > MAX_TITLE_CHARS or not title.isprintable():
        raise CaseError(
            f"{where}: 'title' must be printable text of at most {MAX_TITLE_CHARS} characters "
            f"(no control characters), got {repr(title)[:80]}"
        )
    definition = {
        "title": title,
        "start_deg": [float(x) for x in data["start_deg"]],
        "end_deg": [float(x) for x in data["end_deg"]],
        "weights": [float(w) for w in weights],
        "T0": float(T0),
        "equal_legs": [list(g) for g in groups],
        "paper": dict(paper),
    }
    if number is not None:
        definition["number"] = number
    definition.update(_limit_keys(data, where))
    case = Case(
        number=number,
        title=title,
        start=start,
        end=end,
        weights=(float(weights[0]), float(weights[1])),
        T0=float(T0),
        equal_legs=tuple(tuple(g) for g in groups),
        paper=dict(paper),
        source=source,
        definition=definition,
    )
    _refuse_a_packaged_key(case, where)
    return case


def packaged_case_file(key: str) -> Path | None:
    """The case file of this package whose key is ``key`` (``case1`` .. ``case5``,
    ``case3_fitted``), else None."""
    names = [f"case{n}" for n in CASE_NUMBERS] + list(PACKAGED_CASES)
    return CASE_DIR / f"{key}.toml" if key in names else None


def _refuse_a_packaged_key(case: Case, where: str) -> None:
    """Refuse a case that takes the key of one of this package's cases with another definition
    (number and title aside): its results would be named, and compared, as the paper's."""
    packaged = packaged_case_file(case.key)
    if packaged is None or (case.source and Path(case.source).resolve() == packaged):
        return
    ours = load_case(case.key).definition
    differs = [key for key in CASE_KEYS if key not in ("number", "title") and case.definition.get(key) != ours.get(key)]
    if differs:
        key = differs[0]
        fix = "give it another 'number' (the paper's are 1-5)" if case.number is not None else "rename the file"
        raise CaseError(
            f"{where}: its key '{case.key}' is this package's {case.key} but its '{key}' differs "
            f"({case.definition.get(key)!r}, not {ours.get(key)!r}): results are named by the key, so "
            f"{fix}"
        )


def load_case(spec) -> Case:
    """A case by number (1-5, int or str), by name ('case3', or one of :data:`PACKAGED_CASES`:
    'case3_fitted') or from a TOML file path."""
    text = str(spec).strip()
    if text.lower().startswith("case") and text[4:].strip().isdigit():
        text = text[4:].strip()
    if text.isdigit():
        if int(text) not in CASE_NUMBERS:
            raise CaseError(f"unknown case {text}: the paper has cases {', '.join(map(str, CASE_NUMBERS))}")
        path = CASE_DIR / f"case{int(text)}.toml"
    elif text in PACKAGED_CASES:
        path = CASE_DIR / f"{text}.toml"
    else:
        path = Path(text)
        if not path.is_file():
            raise CaseError(
                f"unknown case '{text}': not a case number 1-5, {', '.join(PACKAGED_CASES)} nor a case file"
            )
    from .fileio import read_input

    try:
        data = tomllib.loads(read_input(path, "case file", "case_bytes").decode())
    except RecursionError:
        raise CaseError(f"case file {path} is not valid TOML: it nests too deeply") from None
    except OSError as exc:
        raise CaseError(f"cannot read the case file {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CaseError(f"case file {path} is not valid TOML: {' '.join(str(exc).split())}") from None
    except CapamanError as exc:
        raise CaseError(str(exc)) from None
    return replace(case_from_dict(data, str(path)), file=str(path))


def all_cases() -> list[Case]:
    """The paper's five cases, in order."""
    return [load_case(n) for n in CASE_NUMBERS]
