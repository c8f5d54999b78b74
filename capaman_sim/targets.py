"""What a command's target names, resolved: a case (its number, name or TOML file) or a trajectory
file (a trajectory JSON, such as a result of the optimisers or of ``capaman evaluate --json``),
into the case it belongs to and the trajectory to run."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from .cases import Case, case_from_dict, load_case
from .errors import CapamanError, CaseError
from .trajectory import DEFAULT_POINTS, DEFAULT_REST, CubicBSplineTrajectory, load_trajectory


class Resolved(NamedTuple):
    """A resolved target: its case (None for a trajectory file that names none), the trajectory,
    the title the commands print, and the trajectory file's parsed document ({} for a case)."""

    case: Case | None
    trajectory: CubicBSplineTrajectory
    title: str
    document: dict


def resolve_trajectory(
    spec: str, n_points: int | None = None, duration: float | None = None, rest: str | None = None
) -> Resolved:
    """A case (number, name or TOML file: :func:`case_trajectory`) or, for a name ending in
    ``.json``, a trajectory file (:func:`trajectory_file`). ``n_points`` and ``rest`` shape a
    case's initial trajectory; ``duration`` (s) time-scales either. Raises
    :class:`~capaman_sim.errors.CapamanError` for what cannot be read or does not apply."""
    if str(spec).lower().endswith(".json"):
        return trajectory_file(spec, duration, rest)
    return case_trajectory(load_case(spec), n_points, duration, rest)


def trajectory_file(spec, duration: float | None = None, rest: str | None = None) -> Resolved:
    """A trajectory JSON file, whatever its name: its trajectory (time-scaled to ``duration`` s
    when given) and its case (:func:`document_case`). Its own end conditions apply: a ``rest``
    other than None is refused."""
    if rest is not None:
        raise CapamanError(
            f"--rest shapes a case's initial trajectory; {spec} is a trajectory file, whose own end conditions apply"
        )
    trajectory, document = load_trajectory(spec)
    case = document_case(document, spec)
    if duration is not None:
        trajectory = trajectory.with_duration(duration)
    return Resolved(case, trajectory, f"trajectory {spec}", document)


def case_trajectory(
    case: Case, n_points: int | None = None, duration: float | None = None, rest: str | None = None
) -> Resolved:
    """A loaded case's initial trajectory on ``n_points`` interpolation points (default
    :data:`~capaman_sim.trajectory.DEFAULT_POINTS`), of ``duration`` s (default T0), with the end
    condition ``rest`` (default the paper's)."""
    n_points = DEFAULT_POINTS if n_points is None else n_points
    rest = rest or DEFAULT_REST
    return Resolved(
        case,
        case.initial_trajectory(n_points=n_points, duration=duration, rest=rest),
        f"{case.name}: {case.title}, initial trajectory{', rest accel' if rest == 'accel' else ''}",
        {},
    )


def document_case(document: dict, spec) -> Case | None:
    """The case a trajectory file (``spec``, parsed into ``document``) belongs to: its
    ``case_definition`` (what every result carries, so a result of any case file can be evaluated
    and replayed back), else its ``case`` (a number or key of the paper's cases), else None.
    Raises :class:`~capaman_sim.errors.CaseError` naming the file for a definition or a case it
    cannot read."""
    definition = document.get("case_definition")
    if definition is not None:
        if not isinstance(definition, dict):
            raise CaseError(f"trajectory file {spec}: 'case_definition' must be a JSON object")
        key = document.get("case_key")
        name = f"{key}.toml" if isinstance(key, str) and key and "/" not in key else f"{Path(spec).stem}.toml"
        try:
            return case_from_dict(definition, name)
        except CaseError as exc:
            raise CaseError(f"trajectory file {spec}: {str(exc).replace(f'case file {name}: ', '')}") from None
    case = document.get("case")
    if case is None:
        return None
    if isinstance(case, bool) or not isinstance(case, (int, str)):
        raise CaseError(f"trajectory file {spec}: 'case' must be a case number or name, got {case!r}")
    return load_case(case)
