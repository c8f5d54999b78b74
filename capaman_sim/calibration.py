"""Calibrations: the model file's robot, or the same robot with its one effective parameter fitted
to the paper's own numbers.

For a fixed shape stretched in time the absolute work of a trajectory obeys E(T) = A / T^2 + G:
A is its inertial part, G the work against gravity. The paper's cases 1 and 4 are one motion at
T0 = 0.3 s and 1 s, and so are cases 2 and 5, so its table gives A and G of two motions, and A/G =
0.52 s^2 for both; the nominal model gives 0.064 s^2 (its work is mostly against gravity). Masses
only move A/G between 0.055 and 0.076 s^2 (their layout) or not at all (a common factor); a length
scale L and the gravity are the one parameter that moves it, and they are the same parameter:
every length x L (densities fixed) gives L^5 E(g / L), in every ratio the robot at gravity g / L.
The **effective gravity** is the one that is fitted (one MJCF option; a length scale would
rescale every body, geom, site, range and keyframe, the masses and inertias, and the absolute
errors of the loop solver); its direction stays the model's.

* ``nominal``: the model file as it is (:func:`~capaman_sim.model.load_model`);
* ``paper``: the same file with its gravity's magnitude set by ``mujoco.MjSpec`` to the g_eff at
  which E0(T0 = 0.3 s) / E0(T0 = 1 s) of the model's initial trajectories equals the paper's, for
  both motion pairs jointly (least squares in the logarithm of the two ratios). The fit is a
  function of the model: a changed robot gets its own (:func:`fit_gravity`), computed when the
  model is loaded (a fraction of a second) and memoised per file content. One overall unit factor
  (the paper's joules per model joule, for reporting only) is fitted on the E0 of cases 1, 2, 4, 5.

Never a second hand-kept MJCF: :func:`calibrated_model` is the one derivation, used by every
command, by sweeps and by the logs' self-contained model
(:func:`capaman_sim.recording.portable_model.portable_mjcf`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
from pathlib import Path

import mujoco
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .errors import CapamanError, ModelError, one_line
from .evaluation import trajectory_energy
from .model import RobotParameters, default_model_path, load_model, model_file
from .trajectory import OPTIMISER_SAMPLES

CALIBRATIONS = ("nominal", "paper")
DEFAULT_CALIBRATION = "nominal"
PAIRS = ((1, 4), (2, 5))  # the paper's cases that share one motion, at T0 = 0.3 s and 1 s
FIT_CASES = (1, 2, 4, 5)  # the unit factor's cases (case 3's directions are unknown: see calibration_report)
FIT_MEASURE = "absolute"


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Which model a run used: what every result, report and log records.

    ``gravity`` is the magnitude of the gravity the model runs at (m/s^2), ``gravity_vector`` its
    vector; ``unit_factor`` the paper's joules per model joule (``paper`` only; reporting only, it
    never enters the dynamics)."""

    name: str
    gravity: float
    gravity_vector: tuple
    unit_factor: float | None = None

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "gravity": self.gravity,
            "gravity_vector": list(self.gravity_vector),
            "unit_factor": self.unit_factor,
        }

    @classmethod
    def from_json(cls, document) -> Calibration:
        """A record written by :meth:`to_json` (a result's ``settings["calibration"]``, a job's),
        checked: a known name and finite numbers."""
        try:
            name, gravity = document["name"], float(document["gravity"])
            vector = tuple(float(x) for x in document["gravity_vector"])
            factor = document.get("unit_factor")
            factor = None if factor is None else float(factor)
        except (KeyError, TypeError, ValueError):
            raise CapamanError(
                f"a calibration record must hold name, gravity and gravity_vector, got {document!r:.80}"
            ) from None
        check_calibration(name)
        if not (
            len(vector) == 3
            and all(map(math.isfinite, (gravity, *vector)))
            and (factor is None or math.isfinite(factor))
        ):
            raise CapamanError("a calibration record holds a number that is not finite")
        return cls(name, gravity, vector, factor)

    def describe(self) -> str:
        """One phrase: 'paper (g = 1.21563 m/s^2, 958.6 paper J per model J)'."""
        text = f"{self.name} (g = {self.gravity:.6g} m/s^2"
        return text + (f", {self.unit_factor:.4g} paper J per model J)" if self.unit_factor is not None else ")")

    def apply(self, spec: mujoco.MjSpec) -> mujoco.MjSpec:
        """Write this calibration's gravity into ``spec`` (the nominal one changes nothing)."""
        if self.name != "nominal":
            spec.option.gravity = list(self.gravity_vector)
        return spec


def check_calibration(name) -> str:
    if name not in CALIBRATIONS:
        raise CapamanError(f"unknown calibration {name!r} (choose from {', '.join(CALIBRATIONS)})")
    return name


def nominal_calibration(model: mujoco.MjModel) -> Calibration:
    """The record of a model run as its file has it."""
    g = np.asarray(model.opt.gravity, dtype=float)
    return Calibration("nominal", float(np.linalg.norm(g)), tuple(g.tolist()))


def with_gravity(params: RobotParameters, gravity: float) -> RobotParameters:
    """The same robot under gravity of magnitude ``gravity`` (m/s^2) in the model's direction:
    what the calibrated model compiles to (tested), without compiling."""
    g = np.asarray(params.gravity, dtype=float)
    norm = float(np.linalg.norm(g))
    if norm == 0:
        raise ModelError("the model has no gravity, so no effective gravity can be fitted")
    return dataclasses.replace(params, gravity=g * (float(gravity) / norm))


def initial_energy_at(params: RobotParameters, case, duration: float | None = None) -> float:
    """Absolute work (J) of ``case``'s initial trajectory stretched to ``duration`` (default T0),
    on the optimisers' grid."""
    return float(trajectory_energy(params, case.initial_trajectory(duration=duration), OPTIMISER_SAMPLES, FIT_MEASURE))


def _paper_cases(cases=None) -> dict:
    from .cases import load_case

    cases = {c.number: c for c in cases} if cases is not None else {n: load_case(n) for n in (1, 2, 3, 4, 5)}
    missing = [n for n in FIT_CASES if n not in cases or "E0" not in cases[n].paper]
    if missing:
        raise CapamanError(f"the calibration needs the paper's E0 of cases {', '.join(map(str, FIT_CASES))}")
    return cases


def fit_gravity(params: RobotParameters, cases=None) -> dict:
    """g_eff (m/s^2) at which the model's E0(case i) / E0(case j) equals the paper's, for each
    motion pair (i, j) of :data:`PAIRS` and jointly (least squares in the logarithm of the
    ratios); with the residuals of the ratios at the joint fit. ``cases``: the paper's cases
    (default the package's). Raises a one-line error where no gravity fits."""
    cases = _paper_cases(cases)
    g_model = float(np.linalg.norm(params.gravity))
    target = {pair: math.log(cases[pair[0]].paper["E0"] / cases[pair[1]].paper["E0"]) for pair in PAIRS}

    def log_ratio(g, pair):
        p = with_gravity(params, g)
        return math.log(initial_energy_at(p, cases[pair[0]]) / initial_energy_at(p, cases[pair[1]]))

    low, high = 1e-4 * g_model, 1e2 * g_model
    per_pair = {}
    for pair in PAIRS:
        residual = lambda g, pair=pair: log_ratio(g, pair) - target[pair]  # noqa: E731 (decreases with g)
        if not residual(low) > 0 > residual(high):
            raise ModelError(
                f"no gravity between {low:.3g} and {high:.3g} m/s^2 gives the paper's "
                f"E0({pair[0]})/E0({pair[1]}) on this model"
            )
        per_pair[pair] = float(brentq(residual, low, high, xtol=1e-13, rtol=1e-13))
    lo, hi = min(per_pair.values()), max(per_pair.values())
    joint = float(
        minimize_scalar(
            lambda g: sum((log_ratio(g, q) - target[q]) ** 2 for q in PAIRS),
            bounds=(0.9 * lo, 1.1 * hi),
            method="bounded",
            options={"xatol": 1e-12},
        ).x
    )
    return {
        "model_gravity": g_model,
        "per_pair": per_pair,
        "joint": joint,
        "ratio_residual": {pair: math.exp(log_ratio(joint, pair) - target[pair]) - 1 for pair in PAIRS},
    }


def unit_factor(params: RobotParameters, cases=None) -> float:
    """The paper's joules per model joule: least squares in the logarithm of the paper's E0 over
    the model's, on cases :data:`FIT_CASES` (``params`` is the calibrated robot)."""
    cases = _paper_cases(cases)
    return float(
        np.exp(np.mean([np.log(cases[n].paper["E0"] / initial_energy_at(params, cases[n])) for n in FIT_CASES]))
    )


def paper_calibration_of(params: RobotParameters, cases=None) -> Calibration:
    """The ``paper`` calibration of the robot ``params`` (its nominal model): :func:`fit_gravity`'s
    joint g_eff and the unit factor at it."""
    g = fit_gravity(params, cases)["joint"]
    calibrated = with_gravity(params, g)
    return Calibration("paper", g, tuple(calibrated.gravity.tolist()), unit_factor(calibrated, cases))


@functools.lru_cache(maxsize=16)
def _paper_calibration(path: str, digest: str) -> Calibration:
    return paper_calibration_of(RobotParameters.from_model(load_model(path)))


def _digest(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise ModelError(f"cannot read the model file {path}: {exc.strerror}") from None


def resolve_calibration(calibration, path=None) -> Calibration:
    """The record of ``calibration`` -- a name of :data:`CALIBRATIONS` or a :class:`Calibration`
    (a recorded one, applied as it is, never refitted) -- for the model file ``path``."""
    if isinstance(calibration, Calibration):
        return calibration
    check_calibration(calibration)
    path = Path(path) if path is not None else default_model_path()
    if calibration == "nominal":
        return nominal_calibration(load_model(path))
    model_file(path)
    return _paper_calibration(str(path.resolve()), _digest(path))


def calibrated_spec(path=None, calibration=DEFAULT_CALIBRATION) -> tuple[mujoco.MjSpec, Calibration]:
    """The model file's ``MjSpec`` with ``calibration`` applied, and its record."""
    path = Path(path) if path is not None else default_model_path()
    record = resolve_calibration(calibration, path)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ModelError(f"model {path} does not parse: {one_line(exc)}") from None
    return record.apply(spec), record


def calibrated_model(
    path: str | os.PathLike | None = None, calibration=DEFAULT_CALIBRATION
) -> tuple[mujoco.MjModel, Calibration]:
    """The compiled model of the file ``path`` (default :func:`default_model_path`) under
    ``calibration`` (a name or a recorded :class:`Calibration`), and its record. ``nominal`` is
    the file compiled as it is; any other is derived from it by ``MjSpec`` here and nowhere else."""
    if calibration == "nominal" or (isinstance(calibration, Calibration) and calibration.name == "nominal"):
        model = load_model(path)
        return model, (calibration if isinstance(calibration, Calibration) else nominal_calibration(model))
    spec, record = calibrated_spec(path, calibration)
    try:
        return spec.compile(), record
    except ValueError as exc:
        raise ModelError(f"model {path or default_model_path()} does not compile: {one_line(exc)}") from None


def calibrated_parameters(path=None, calibration=DEFAULT_CALIBRATION):
    """(compiled model, its :class:`~capaman_sim.model.RobotParameters`, the calibration record)."""
    model, record = calibrated_model(path, calibration)
    return model, RobotParameters.from_model(model), record
