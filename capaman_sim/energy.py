"""Actuator energy of a trajectory (paper eq. 12) in four measures (``docs/energy-and-optimisation.md``).

The paper writes E = integral of sum_k tau_k alpha_dot_k dt, the signed work. Signed work cannot be
what it minimised: in case 1 the platform ends at its start height, so the signed work is exactly
zero, yet E0 = 684.65 J is reported. Its figures fit the work counted without regeneration,
integral of sum_k |tau_k alpha_dot_k| dt, so "absolute" is the default measure here. Every result
says which measure it uses.

Integration is the trapezoidal rule on the sample grid (uniform in the evaluators here), written as
a sum so that numpy and JAX run the same code (:mod:`capaman_sim.arrays`).

Only ``signed`` and ``copper`` are smooth in tau and alpha_dot; ``absolute`` and ``positive`` have
a kink wherever one sample's power tau_k alpha_dot_k is exactly zero (a crank at rest for an
instant, or a torque through zero), where |x| and max(x, 0) have no derivative. They are kept
exactly as defined; what a differentiated evaluation does there is stated in
``optimize.gradients``.
"""

from __future__ import annotations

from .arrays import namespace
from .errors import CapamanError

MEASURES = {
    "signed": ("J", "signed work, integral of sum tau alpha_dot dt (eq. 12 as printed)"),
    "absolute": ("J", "absolute work, integral of sum |tau alpha_dot| dt (fits the paper's figures)"),
    "positive": ("J", "positive work, integral of sum max(tau alpha_dot, 0) dt (no regeneration credit)"),
    "copper": ("N^2 m^2 s", "copper-loss measure, integral of sum tau^2 dt"),
}
DEFAULT_MEASURE = "absolute"


def check_measure(measure: str) -> str:
    """``measure`` if it is a known energy measure, else a :class:`CapamanError` listing them."""
    if measure not in MEASURES:
        raise CapamanError(f"unknown energy measure '{measure}' (choose from {', '.join(MEASURES)})")
    return measure


def _integrand(measure: str, tau, alpha_dot, leg_axis: int):
    xp = namespace(tau, alpha_dot)
    power = tau * alpha_dot
    if measure == "signed":
        return xp.sum(power, axis=leg_axis)
    if measure == "absolute":
        return xp.sum(xp.abs(power), axis=leg_axis)
    if measure == "positive":
        return xp.sum(xp.maximum(power, 0.0), axis=leg_axis)
    return xp.sum(tau * tau, axis=leg_axis)


def trapezoid(y, t):
    """The trapezoidal rule over the last axis: y and t (..., S) -> (...)."""
    xp = namespace(y, t)
    return xp.sum((t[..., 1:] - t[..., :-1]) * (y[..., 1:] + y[..., :-1]) / 2.0, axis=-1)


def energy(t, tau, alpha_dot, measure: str = DEFAULT_MEASURE, leg_axis: int = -1):
    """One energy measure over time samples: t (..., S) in s, tau and alpha_dot (..., S, 3) in
    N m and rad/s (or legs first, (3, ..., S), with ``leg_axis=0``). Returns (...), in the
    measure's unit (:data:`MEASURES`)."""
    xp = namespace(t, tau, alpha_dot)
    return trapezoid(
        _integrand(check_measure(measure), xp.asarray(tau), xp.asarray(alpha_dot), leg_axis), xp.asarray(t)
    )


def energies(t, tau, alpha_dot, leg_axis: int = -1) -> dict:
    """Every measure of :data:`MEASURES`, as a dict of arrays of shape (...)."""
    return {name: energy(t, tau, alpha_dot, name, leg_axis) for name in MEASURES}
