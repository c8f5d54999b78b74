"""Plots of the validation and the reproduction, at publication quality: crank angles against
time (the paper's Fig. 3, 5, 6, 8, 9), the platform centre's path in 3D (Fig. 4, 7), analytic
against simulated torques, the timestep convergence and the energy-time fronts. (The numbers a
verdict holds are its metrics, ``validate.metrics``; "plot" and "figure" here mean a matplotlib
figure.)

Drawn with matplotlib's object-oriented API (:class:`matplotlib.figure.Figure`), which needs no
pyplot and no backend selection: nothing here changes matplotlib's global state (the font sizes
are set in an ``rc_context`` around each figure). Every figure is written as a PNG at
:data:`DPI` and as an SVG beside it (same name, ``.svg``), both with the one layout the PNG
computed (:func:`save_figure`).

What a reader can trust:

* a curve that coincides with an earlier one (within :data:`COINCIDENT` of the data's range,
  about a line's width) is drawn on top of it dashed, in its own colour, and its legend entry
  says "identical to ..." (or, for paths, "same path as ...") or "indistinguishable from ...
  (within 1 %)";
* 3D paths have equal scales on x, y and z (a millimetre is as long on every axis); a
  coordinate that varies only by round-off (below 1e-9 of the path's size) is drawn constant,
  so a straight line is drawn as one;
* the convergence plot has a first-order reference slope and its ticks at the timesteps;
* the fronts' log axes have plain tick labels (0.2, 0.5, 1, 2).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from capaman_sim import fileio
from capaman_sim.kinematics import forward_kinematics

if TYPE_CHECKING:  # matplotlib is imported where a plot is drawn, never on import
    from matplotlib.typing import RcKeyType

DPI = 200
COINCIDENT = 1e-2  # of the data's range, about a line's width: closer, one curve would hide another
ROUND_OFF = 1e-9  # of the data's range: a coordinate varying less is constant, curves closer are identical
RC: dict[RcKeyType, Any] = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "svg.fonttype": "none",
}
FRONT_RC: dict[RcKeyType, Any] = {"font.size": 10, "legend.fontsize": 8.5, "svg.fonttype": "none"}
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
DASHES = ((0, (5, 4)), (4, (2, 4)), (0, (1, 2)))


def new_figure(**kwargs):
    """A :class:`matplotlib.figure.Figure`, outside pyplot's state machine."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def styled(function):
    """Run a plotting function inside ``rc_context(RC)``: rc values are read as artists are
    created (and some as a figure is saved), so the whole body must run inside it."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        import matplotlib as mpl

        with mpl.rc_context(RC):
            return function(*args, **kwargs)

    return wrapper


def png_and_svg(fig, path) -> list[Path]:
    """``fig`` as a PNG at :data:`DPI` to ``path`` and as an SVG beside it, each written
    atomically (a previous file is never lost); returns both paths. A layout engine (constrained
    layout) lays the figure out once, for the PNG: the SVG is drawn with that layout (the engine
    is put back afterwards), since laying it out again at the SVG's 72 dpi costs as much as the
    drawing and moves the axes by a fraction of a point."""
    png, svg = Path(path), Path(path).with_suffix(".svg")
    fileio.save_figure(fig, png, dpi=DPI)
    engine = fig.get_layout_engine()
    if engine is None:  # a figure with manual margins: nothing to keep
        fileio.save_figure(fig, svg)
        return [png, svg]
    fig.set_layout_engine("none")  # keeps the axes where the PNG's layout put them
    try:
        fileio.save_figure(fig, svg)
    finally:
        fig.set_layout_engine(engine)
    return [png, svg]


@styled
def save_figure(fig, path) -> list[Path]:
    """:func:`png_and_svg` inside ``rc_context(RC)``, the context this module's plots are drawn in."""
    return png_and_svg(fig, path)


def plain(value, _position=None) -> str:
    """A tick label without mathtext: 1, 0.25, 2e-05."""
    return f"{value:g}"


def powers_of_ten(value, _position=None) -> str:
    """A log-axis tick label: '2×10⁻⁴' as mathtext, plain for 0.01 to 100."""
    if value <= 0:
        return ""
    exponent = int(np.floor(np.log10(value) + 1e-9))
    mantissa = value / 10.0**exponent
    if -2 <= exponent <= 2:
        return f"{value:g}"
    return f"$10^{{{exponent}}}$" if abs(mantissa - 1) < 1e-9 else f"${mantissa:g}\\times10^{{{exponent}}}$"


def log_ticks(axis, formatter=plain) -> None:
    """Major ticks at 1, 2, 5 x 10^k with ``formatter`` labels; unlabelled minor ticks."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(formatter))
    axis.set_minor_formatter(NullFormatter())


def _pointwise(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b))) if a.shape == b.shape else np.inf


def _to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` (n, d) to the polyline ``line`` (m, d)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    length2 = np.maximum(np.sum(ab**2, axis=-1), 1e-300)
    s = np.clip(np.sum((points[:, None, :] - a[None]) * ab[None], axis=-1) / length2[None], 0.0, 1.0)
    nearest = a[None] + s[..., None] * ab[None]
    return np.sqrt(np.sum((points[:, None, :] - nearest) ** 2, axis=-1)).min(axis=1)


def path_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance between two polylines (n, d), (m, d), point to segment: the
    same geometric path followed with another timing is at distance ~0."""
    if len(a) < 2 or len(b) < 2:
        return float(np.sqrt(np.sum((a[:, None] - b[None]) ** 2, axis=-1)).min())
    return float(max(_to_polyline(a, b).max(), _to_polyline(b, a).max()))


def curve_styles(
    labels, data, distance=_pointwise, word="identical to", names=None, per_column: bool = True
) -> list[tuple[dict, str]]:
    """(line style, legend label) per curve of ``data`` (arrays (n, d)). A curve that lies within
    :data:`COINCIDENT` (about a line's width) of an earlier one is drawn on top of it with a
    dash pattern (another for each further one) and labelled '<label>; <word> <earlier name>'
    when the two agree to round-off, '<label>; indistinguishable from <earlier name> (within 1 %)'
    otherwise (``names`` default to the labels). Distances are relative to each column's range
    over all curves (``per_column``) or to the largest range (curves in one unit, e.g. paths)."""
    names = list(names or labels)
    data = [np.atleast_2d(np.asarray(d, dtype=float).T).T for d in data]  # (n,) -> (n, 1)
    ranges = np.ptp(np.vstack(data), axis=0)
    scale = np.where(ranges > 0, ranges, 1.0) if per_column else max(float(ranges.max()), 1e-300)
    scaled = [d / scale for d in data]
    owners: list[int] = []
    out: list[tuple[dict, str]] = []
    repeats: dict[int, int] = {}
    for i, (label, curve) in enumerate(zip(labels, scaled, strict=True)):
        gap = {j: distance(scaled[j], curve) for j in range(i) if owners[j] == j}
        owner = next((j for j, g in gap.items() if g <= COINCIDENT), i)
        owners.append(owner)
        style = {"color": COLORS[i % len(COLORS)], "lw": 2.2 if i == 0 else 1.8}
        if owner != i:
            n = repeats.get(owner, 0)
            repeats[owner] = n + 1
            style["ls"] = DASHES[n % len(DASHES)]
            label = (
                f"{label}; {word} {names[owner]}"
                if gap[owner] <= ROUND_OFF
                else f"{label}; indistinguishable from {names[owner]} (within 1 %)"
            )
        out.append((style, label))
    return out


def without_round_off(points: np.ndarray) -> np.ndarray:
    """``points`` (n, d) with every coordinate that varies by less than :data:`ROUND_OFF` of the
    largest range set to its mean (a straight line stays straight when drawn)."""
    points = np.array(points, dtype=float)
    size = float(np.max(np.ptp(points, axis=0))) or 1.0
    for k in range(points.shape[1]):
        if np.ptp(points[:, k]) < ROUND_OFF * size:
            points[:, k] = points[:, k].mean()
    return points


def equal_axes_3d(ax, points: np.ndarray, pad: float = 0.08) -> np.ndarray:
    """Equal scales on a 3D axes: each axis spans max(its range, a quarter of the largest range,
    5 units) plus ``pad``, centred on the data, and the box has the spans' proportions."""
    from matplotlib.ticker import MaxNLocator

    lo, hi = points.min(axis=0), points.max(axis=0)
    spans = np.maximum(hi - lo, max(0.25 * float(np.max(hi - lo)), 5.0)) * (1 + 2 * pad)
    centre = 0.5 * (lo + hi)
    for axis, setter, c, span in zip(
        (ax.xaxis, ax.yaxis, ax.zaxis), (ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, spans, strict=True
    ):
        setter(c - span / 2, c + span / 2)
        # a short axis gets fewer ticks, so its labels do not run into each other
        axis.set_major_locator(
            MaxNLocator(nbins=max(2, min(5, int(round(5 * span / spans.max())))), steps=[1, 2, 5, 10])
        )
        axis.get_major_formatter().set_useOffset(False)
    ax.set_box_aspect(tuple(spans))
    return spans


def plot_crank_angles(path, case, trajectories: dict, samples: int = 301) -> list[Path]:
    """:func:`crank_angles_figure` saved to ``path`` (PNG) and beside it (SVG)."""
    return save_figure(crank_angles_figure(case, trajectories, samples), path)


@styled
def crank_angles_figure(case, trajectories: dict, samples: int = 301):
    """alpha_k(t) in degrees for each labelled trajectory ({label: CubicBSplineTrajectory}), with
    the case's angle bounds."""
    labels = [f"{label}, T = {float(trajectory.duration):.3f} s" for label, trajectory in trajectories.items()]
    grids = [trajectory.sample(samples) for trajectory in trajectories.values()]
    # coincident means the same curve on every leg: time and all three angles together
    data = [np.column_stack([g.t, np.degrees(g.alpha)]) for g in grids]
    styles = curve_styles(labels, data, names=list(trajectories))
    fig = new_figure(figsize=(12, 4.0), layout="constrained")
    axes = fig.subplots(1, 3)
    for k, ax in enumerate(axes):
        for (style, label), d in zip(styles, data, strict=True):
            ax.plot(d[:, 0], d[:, 1 + k], label=label, **style)
        bound = {"color": "0.55", "lw": 0.9, "ls": (0, (1, 1.5))}
        ax.axhline(np.degrees(case.lower[k]), **bound, label="angle bounds of the case")
        ax.axhline(np.degrees(case.upper[k]), **bound)
        ax.set_title(f"{case.name}: leg {k + 1}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"alpha_{k + 1} (deg)")
        ax.grid(True, lw=0.4, alpha=0.5)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False)
    return fig


def plot_platform_path(path, params, case, trajectories: dict, samples: int = 301) -> list[Path]:
    """:func:`platform_path_figure` saved to ``path`` (PNG) and beside it (SVG)."""
    return save_figure(platform_path_figure(params, case, trajectories, samples), path)


@styled
def platform_path_figure(params, case, trajectories: dict, samples: int = 301):
    """The platform centre P in 3D (mm) along each labelled trajectory, equal scales on the
    three axes; a path that another one follows is marked as such in the legend."""
    labels = list(trajectories)
    paths = [
        without_round_off(1e3 * forward_kinematics(params, t.sample(samples).alpha).position)
        for t in trajectories.values()
    ]
    fig = new_figure(figsize=(6.4, 6.2))  # manual margins: constrained layout clips 3D labels
    ax = fig.add_axes((0.0, 0.13, 0.9, 0.8), projection="3d")
    for (style, label), P in zip(
        curve_styles(labels, paths, path_distance, "same path as", per_column=False), paths, strict=True
    ):
        ax.plot(P[:, 0], P[:, 1], P[:, 2], label=label, **style)
    start, end = paths[0][0], paths[0][-1]
    ends_meet = np.linalg.norm(end - start) < COINCIDENT * max(float(np.max(np.ptp(paths[0], axis=0))), 1e-9)
    ax.scatter(
        *start,
        marker="o",
        facecolors="none",
        edgecolors="k",
        s=80,
        lw=1.5,
        depthshade=False,
        label="start and end" if ends_meet else "start",
    )
    if not ends_meet:
        ax.scatter(*end, marker="s", color="k", s=24, depthshade=False, label="end")
    equal_axes_3d(ax, np.vstack(paths))
    ax.set_xlabel("x (mm)", labelpad=8)
    ax.set_ylabel("y (mm)", labelpad=8)
    ax.set_zlabel("z (mm)", labelpad=14)
    fig.suptitle(f"{case.name}: path of the platform centre P (equal scales)")
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncols=2, frameon=False)
    return fig


def plot_torques(path, name, replays, transient: float = 0.0) -> list[Path]:
    """:func:`torques_figure` saved to ``path`` (PNG) and beside it (SVG)."""
    return save_figure(torques_figure(name, replays, transient), path)


@styled
def torques_figure(name, replays, transient: float = 0.0):
    """Analytic, inverse-replay and simulated torque per leg, and their differences, of a
    :class:`~capaman_sim.simulation.replay.ReplaySet`; ``transient`` (s) is the verdict's start
    window, shaded."""
    plan = replays.plan
    t = plan.t
    fig = new_figure(figsize=(12, 6.4), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    curves = [
        ("analytic (Newton-Euler)", plan.tau),
        ("MuJoCo inverse replay", replays.inverse.tau),
        ("MuJoCo feedback alone", replays.feedback.tau),
    ]
    styles = curve_styles([c[0] for c in curves], [c[1] for c in curves])
    # the three agree closely by design: the widest line first, so that each shows around the next
    looks = ({"color": "k", "lw": 3.2}, {"color": "tab:cyan", "lw": 1.3}, {"color": "tab:red", "lw": 1.3})
    order = (0, 2, 1)  # analytic, feedback, then the inverse replay on top
    for k in range(3):
        ax = axes[0, k]
        for i in order:
            (style, label), (_, tau) = styles[i], curves[i]
            ax.plot(t, tau[:, k], label=label, **{**style, **looks[i]})
        ax.set_title(f"{name}, leg {k + 1}")
        ax.set_ylabel("tau (N m)")
        ax.grid(True, lw=0.4, alpha=0.5)
        diff = axes[1, k]
        diff.axvspan(0, transient, color="0.9", label="start window (left out of the feedback figures)")
        diff.plot(t, replays.feedback.tau[:, k] - plan.tau[:, k], color="tab:red", lw=1, label="feedback - analytic")
        diff.plot(
            t, replays.feedforward.tau[:, k] - plan.tau[:, k], color="tab:blue", lw=1, label="feed-forward - analytic"
        )
        after = t >= transient
        limit = 5 * np.std(replays.feedback.tau[after, k] - plan.tau[after, k]) + 1e-6
        diff.set_ylim(-limit, limit)
        diff.set_xlabel("t (s)")
        diff.set_ylabel("d tau (N m)")
        diff.grid(True, lw=0.4, alpha=0.5)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles, labels = [handles[order.index(i)] for i in range(3)], [labels[order.index(i)] for i in range(3)]
    more, more_labels = axes[1, 0].get_legend_handles_labels()
    fig.legend(handles + more, labels + more_labels, loc="outside lower center", ncols=3, frameon=False)
    return fig


def reference_slope(ax, x, y, order: int = 1, label: str | None = None) -> None:
    """A dashed line of slope ``order`` on log-log axes through the point of smallest x."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    i = int(np.argmin(x))
    ends = np.array([x.min(), x.max()])
    ax.plot(
        ends, y[i] * (ends / x[i]) ** order, color="0.4", ls="--", lw=1.2, label=label or f"order {order} reference"
    )


def plot_convergence(path, rows) -> list[Path]:
    """:func:`convergence_figure` saved to ``path`` (PNG) and beside it (SVG)."""
    return save_figure(convergence_figure(rows), path)


@styled
def convergence_figure(rows):
    """Replay errors against the timestep, per mode and loop time constant (rows of
    :func:`validate.convergence.convergence_study`), with a first-order reference slope."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    fig = new_figure(figsize=(11, 5.0), layout="constrained")
    axes = fig.subplots(1, 2)
    timesteps = sorted({r["timestep"] for r in rows})
    constants = sorted({r["loop_timeconst"] for r in rows})
    for tc, colour in zip(constants, COLORS, strict=False):
        for mode in ("feedforward", "feedback"):
            chosen = [r for r in rows if r["loop_timeconst"] == tc and r["mode"] == mode]
            points = sorted((r["timestep"], r["rms_rel"], r["loop_violation"]) for r in chosen if "rms_rel" in r)
            diverged = sorted(1e3 * r["timestep"] for r in chosen if "diverged" in r)
            if not points:
                continue
            dt, error, loop = (np.array(v, dtype=float) for v in zip(*points, strict=True))
            label = f"{mode}, loop time constant {1e3 * tc:g} ms"
            if diverged:
                label += f" (diverged at {', '.join(f'{d:g}' for d in diverged)} ms)"
            # feedback points larger and hollow: visible where they fall on the feed-forward ones
            style = (
                {"marker": "o", "ls": "-", "color": colour, "ms": 6}
                if mode == "feedforward"
                else {"marker": "s", "ls": ":", "color": colour, "ms": 10, "mfc": "none", "mew": 1.5}
            )
            axes[0].loglog(1e3 * dt, error, label=label, **style)
            axes[1].loglog(1e3 * dt, loop, label=label, **style)
            if mode == "feedforward" and tc == constants[0]:
                for ax, y in ((axes[0], error), (axes[1], loop)):
                    reference_slope(ax, 1e3 * dt, y, 1, "first order (proportional to the timestep)")
    for ax, title, ylabel in (
        (axes[0], "feed-forward torque error", "RMS torque difference / RMS torque"),
        (axes[1], "loop closure", "max loop violation (m)"),
    ):
        ax.xaxis.set_major_locator(FixedLocator([1e3 * dt for dt in timesteps]))
        ax.xaxis.set_major_formatter(FuncFormatter(plain))
        ax.xaxis.set_minor_locator(NullLocator())
        log_ticks(ax.yaxis, powers_of_ten)
        ax.set_xlabel("timestep (ms)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="major", lw=0.4, alpha=0.6)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False)
    return fig


def plot_front(path, study: dict, case, marks: dict) -> list[Path]:
    """:func:`front_figure` saved to ``path`` (PNG) and beside it (SVG), in its
    ``rc_context(FRONT_RC)``."""
    import matplotlib as mpl

    fig = front_figure(study, case, marks)
    with mpl.rc_context(FRONT_RC):
        return png_and_svg(fig, path)


def front_figure(study: dict, case, marks: dict):
    """E against T on log-log axes with plain tick labels of a
    :func:`~optimize.pareto.pareto_study` document ``study``: both fronts, the time-scaling
    curve, and ``marks`` {label: (T s, E J)} (:func:`~optimize.pareto.front_marks`)."""
    import matplotlib as mpl

    with mpl.rc_context(FRONT_RC):
        fig = new_figure(figsize=(7.5, 5.6), layout="constrained")
        ax = fig.subplots()
        eps, front, scaled = study["epsilon_constraint"], study["nsga2"], study["time_scaling"]
        ax.plot(scaled["T"], scaled["E"], "-", color="0.55", lw=1.5, label="initial shape, time-scaled")
        ax.plot(eps["T"], eps["E"], "o-", color="tab:blue", lw=1.5, label="epsilon-constraint (min E at fixed T)")
        ax.plot(front["T"], front["E"], "x", color="tab:orange", ms=6, label="NSGA-II")
        styles = iter(["ks", "r^", "mv", "g*", "cD", "yP"])
        for label, (T, E) in marks.items():
            ax.plot([T], [E], next(styles), markersize=9, label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):  # ticks at 1, 2, 5 x 10^k labelled 0.2, 0.5, 1, 2
            log_ticks(axis)
        ax.set_xlabel("duration T (s)")
        ax.set_ylabel(f"{study['measure']} energy E (J)")
        ax.set_title(f"{case.name}: energy-time trade-off")
        ax.grid(True, which="major", lw=0.4, alpha=0.6)
        ax.grid(True, which="minor", lw=0.3, alpha=0.25)
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, frameon=False)
    return fig
