"""The preamble the commands share: the model under its calibration, the targets resolved and
checked, and the check of the outputs against what the command reads.

Every command that runs on the model starts a :class:`Session`; every target it runs on comes
from one of the session's three resolvers, which all end in the same checks (the calibration a
result file was made on, the crank ranges and the workspace, the case's angle bounds), so that no
command skips a check another applies.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capaman_sim.errors import CapamanError

from .outputs import check_outputs

if TYPE_CHECKING:  # the modules below import mujoco, which waits for the OpenGL backend
    from capaman_sim.calibration import Calibration
    from capaman_sim.cases import Case
    from capaman_sim.model import RobotParameters
    from capaman_sim.targets import Resolved
    from capaman_sim.trajectory import CubicBSplineTrajectory


@dataclass(frozen=True)
class Target:
    """A trajectory a command runs on, resolved and checked: ``spec`` as given, its ``case`` (None
    for a trajectory file that names none), the ``trajectory``, the ``title`` the command prints,
    the trajectory file's parsed ``document`` ({} for a case), the grid of ``samples`` its bounds
    were checked on, and the trajectory ``file`` it was read from (None for a case)."""

    spec: str
    case: Case | None
    trajectory: CubicBSplineTrajectory
    title: str
    document: dict
    samples: int
    file: str | None


@dataclass(frozen=True)
class Session:
    """The command line's ``args``, and the compiled ``model``, its ``params`` and the
    ``calibration`` record of --model under --calibration
    (:func:`capaman_sim.calibration.calibrated_parameters`, the one derivation)."""

    args: argparse.Namespace
    model: Any  # mujoco.MjModel
    params: RobotParameters
    calibration: Calibration

    @classmethod
    def start(cls, args: argparse.Namespace) -> Session:
        from capaman_sim.calibration import calibrated_parameters

        return cls(args, *calibrated_parameters(args.model, args.calibration))

    @property
    def model_path(self) -> Path:
        return model_path(self.args)

    def target(self, spec: str, duration: float | None = None, rest: str | None = None) -> Target:
        """A case or a trajectory file, told apart by its name
        (:func:`capaman_sim.targets.resolve_trajectory`), to be simulated."""
        from capaman_sim.targets import resolve_trajectory

        resolved = resolve_trajectory(spec, duration=duration, rest=rest)
        return self._checked(spec, resolved, spec if resolved.document else None)

    def trajectory_file(
        self,
        path: str,
        duration: float | None = None,
        rest: str | None = None,
        simulated: bool = True,
        samples: int | None = None,
    ) -> Target:
        """A trajectory file, whatever its name (:func:`capaman_sim.targets.trajectory_file`)."""
        from capaman_sim.targets import trajectory_file

        return self._checked(path, trajectory_file(path, duration, rest), path, simulated, samples)

    def case_target(
        self,
        case: Case,
        n_points: int | None = None,
        duration: float | None = None,
        rest: str | None = None,
        simulated: bool = True,
        samples: int | None = None,
    ) -> Target:
        """A loaded case's initial trajectory (:func:`capaman_sim.targets.case_trajectory`)."""
        from capaman_sim.targets import case_trajectory

        return self._checked(case.name, case_trajectory(case, n_points, duration, rest), None, simulated, samples)

    def _checked(
        self, spec: str, resolved: Resolved, file: str | None, simulated: bool = True, samples: int | None = None
    ) -> Target:
        """The checks every target passes: a warning when a result file was made on another
        calibration; for a ``simulated`` target the crank ranges and the workspace
        (:func:`~capaman_sim.evaluation.check_trajectory`; ``capaman evaluate`` judges them as
        limit figures instead); the case's angle bounds on ``samples`` points (default: the check
        grid of a simulated target, else the grid a result file was computed on, else the default
        grid of an evaluation). Raises :class:`~capaman_sim.errors.TrajectoryError`."""
        from capaman_sim.evaluation import SIMULATION_CHECK_SAMPLES, check_trajectory
        from capaman_sim.trajectory import EVALUATION_SAMPLES, check_bounds

        case, trajectory, title, document = resolved
        _warn_other_calibration(document, self.calibration, spec)
        if simulated:
            check_trajectory(self.params, trajectory)
        if samples is None:
            recorded = (document.get("settings") or {}).get("samples")
            samples = SIMULATION_CHECK_SAMPLES if simulated else recorded or EVALUATION_SAMPLES
        if case is not None:
            check_bounds(trajectory, case.lower, case.upper, samples)
        return Target(str(spec), case, trajectory, title, document, samples, file)

    def check_outputs(
        self,
        outputs: dict,
        cases: Iterable[Case | None] = (),
        files: dict | None = None,
        folders: dict | None = None,
    ) -> None:
        """:func:`capaman.outputs.check_outputs` against everything the command reads
        (:func:`command_inputs`)."""
        check_outputs(outputs, command_inputs(self.args, cases, files), folders)


def command_inputs(args: argparse.Namespace, cases: Iterable[Case | None] = (), files: dict | None = None) -> dict:
    """What a command reads, {what: path}, for the check that no output overwrites it: the model
    file (the default one too), the file of every case read (the package's own too) and
    ``files`` ({option: path or None})."""
    inputs: dict[str, Any] = {"--model": model_path(args)}
    inputs.update({f"the case file of {case.name}": case.file for case in cases if case is not None and case.file})
    inputs.update(files or {})
    return inputs


def model_path(args: argparse.Namespace) -> Path:
    """The --model file, else the default model's."""
    from capaman_sim.model import default_model_path

    return Path(args.model) if args.model else default_model_path()


def _warn_other_calibration(document: dict, calibration: Calibration, spec: str) -> None:
    """A warning on stderr when a result file was made on another calibration than this run's."""
    recorded = ((document or {}).get("settings") or {}).get("calibration")
    name = recorded.get("name") if isinstance(recorded, dict) else None
    if isinstance(name, str) and name != calibration.name:
        print(
            f"capaman: warning: {spec} was made with --calibration {name[:20]}; this run uses "
            f"--calibration {calibration.name}",
            file=sys.stderr,
        )


def load_cases(text: str) -> list[Case]:
    """The cases of a --case/--cases list ('all', one case, or a comma-separated list), refused
    when two share a key: the key names every file and report entry of a case, so one would
    overwrite the other."""
    from capaman_sim.cases import CASE_NUMBERS, load_case

    if text.strip().lower() == "all":
        specs = [str(n) for n in CASE_NUMBERS]
    else:
        specs = [part.strip() for part in text.split(",") if part.strip()] or [text]
    cases = [load_case(spec) for spec in specs]
    refuse_same_keys([(case.key, case_label(case)) for case in cases])
    return cases


def case_label(case: Case) -> str:
    """'case 1' for one of the package's case files, else 'the case file PATH'."""
    from capaman_sim.cases import packaged_case_file

    packaged = packaged_case_file(case.key)
    if case.file is None or (packaged is not None and Path(case.file).resolve() == packaged):
        return case.name
    return f"the case file {case.file}"


def refuse_same_keys(entries: Iterable[tuple[str, str]]) -> None:
    """Refuse (key, label) entries of one run in which two share a key."""
    seen: dict[str, str] = {}
    for key, label in entries:
        if key in seen:
            if seen[key] == label:
                raise CapamanError(f"{label} is given twice")
            raise CapamanError(
                f"{seen[key]} and {label} both have the key '{key}', which names their results and "
                "report entries: give each its own name"
            )
        seen[key] = label
