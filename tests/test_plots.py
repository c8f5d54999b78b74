"""Plots a reviewer accepts: a straight path drawn straight with equal scales on the three
axes, no curve hidden under another without the legend saying so, a first-order reference slope
and readable ticks on the convergence plot, plain Pareto ticks, PNG at >= 150 dpi with an SVG
beside it."""

import matplotlib as mpl
import numpy as np
import pytest
from PIL import Image

from capaman_sim.simulation.replay import replay_trajectory
from capaman_sim.simulation.settings import ReplaySettings
from validate.plots import (
    convergence_figure,
    crank_angles_figure,
    front_figure,
    platform_path_figure,
    plot_crank_angles,
    plot_front,
    save_figure,
    torques_figure,
)


def legend_labels(fig):
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_a_vertical_path_is_drawn_as_a_straight_line_with_equal_scales(params, cases):
    """Case 1 moves P straight up and down: x and y vary by round-off only (1e-14 mm), which must
    not become a zigzag on a 1e-15 mm axis; every axis has the same length per millimetre."""
    case = cases[0]
    fig = platform_path_figure(params, case, {"initial": case.initial_trajectory()})
    ax = fig.axes[0]
    x, y, z = ax.lines[0].get_data_3d()
    assert np.ptp(x) == 0.0 and np.ptp(y) == 0.0 and np.ptp(z) > 10.0  # mm
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    box = np.array(ax.get_box_aspect())
    np.testing.assert_allclose(box / spans, (box / spans)[0], rtol=1e-9)  # equal scales
    assert spans.min() >= 5.0  # a straight line gets a readable few millimetres around it
    assert "start and end" in legend_labels(fig)  # case 1 returns to its start: one marker says so


def test_equal_scales_on_a_curved_path(params, cases):
    case = cases[2]
    fig = platform_path_figure(params, case, {"initial": case.initial_trajectory()})
    ax = fig.axes[0]
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    np.testing.assert_allclose(np.array(ax.get_box_aspect()) / spans, ax.get_box_aspect()[0] / spans[0], rtol=1e-9)


def test_a_curve_under_another_is_named_in_the_legend_and_drawn_dashed_on_top(params, cases):
    case = cases[2]
    same = case.initial_trajectory()
    shown = {"initial": same, "paper's GA": case.initial_trajectory(), "slower": same.with_duration(0.45)}
    fig = crank_angles_figure(case, shown)
    labels = legend_labels(fig)
    assert "paper's GA, T = 0.300 s; identical to initial" in labels
    assert not any("slower" in label and "identical" in label for label in labels)
    lines = {line.get_label(): line for line in fig.axes[0].lines}
    assert lines["paper's GA, T = 0.300 s; identical to initial"].get_linestyle() == "--"
    assert lines["initial, T = 0.300 s"].get_linestyle() == "-"
    path = platform_path_figure(params, case, shown)  # the same path at another speed is the same path
    assert "slower; same path as initial" in legend_labels(path)


def test_a_curve_a_hundredth_of_a_degree_from_another_is_named_too(params, cases):
    """The faithful GA may end a hair from the initial trajectory (0.013 deg on case 3): drawn,
    it hides the initial curve all the same."""
    from capaman_sim.trajectory import CubicBSplineTrajectory

    case = cases[2]
    initial = case.initial_trajectory()
    nudged = CubicBSplineTrajectory(initial.control_points + np.radians(0.05), initial.duration)
    labels = legend_labels(crank_angles_figure(case, {"initial": initial, "paper's GA": nudged}))
    assert "paper's GA, T = 0.300 s; indistinguishable from initial (within 1 %)" in labels
    moved = CubicBSplineTrajectory(initial.control_points + np.radians(2.0), initial.duration)
    assert not any(
        "initial" in label
        for label in legend_labels(crank_angles_figure(case, {"initial": initial, "moved": moved}))[1:]
    )


def test_the_inverse_replay_hidden_under_the_analytic_torque_is_named(model, params, cases):
    trajectory = cases[2].initial_trajectory().with_duration(0.1)
    replays = replay_trajectory(model, params, trajectory, ReplaySettings(), open_loop=False)
    labels = legend_labels(torques_figure("case 3", replays))
    assert "MuJoCo inverse replay; identical to analytic (Newton-Euler)" in labels
    assert "MuJoCo feedback alone" in labels  # the servo's start-up lag keeps it apart


def test_convergence_plot_has_a_first_order_slope_and_plain_timestep_ticks():
    rows = [
        {
            "loop_timeconst": 0.002,
            "timestep": dt,
            "mode": mode,
            "rms_rel": 1e-4 * dt / 0.00025 * (1 + k),
            "loop_violation": 2e-6 * dt / 0.00025,
        }
        for dt in (0.00025, 0.0005, 0.001, 0.002)
        for k, mode in enumerate(("feedforward", "feedback"))
    ]
    fig = convergence_figure(rows)
    for ax in fig.axes:
        reference = next(line for line in ax.lines if line.get_label().startswith("first order"))
        x, y = reference.get_data()
        assert np.log(y[1] / y[0]) / np.log(x[1] / x[0]) == pytest.approx(1.0)
        fig.canvas.draw()
        assert [t.get_text() for t in ax.get_xticklabels()] == ["0.25", "0.5", "1", "2"]


def test_pareto_ticks_are_plain_numbers():
    study = {
        "measure": "absolute",
        "epsilon_constraint": {"T": [0.2, 0.5, 1.0], "E": [2.0, 1.0, 0.9]},
        "nsga2": {"T": [0.15, 0.4, 1.2], "E": [3.0, 1.2, 0.88]},
        "time_scaling": {"T": [0.2, 0.5, 1.0], "E": [2.5, 1.3, 1.0]},
    }
    fig = front_figure(study, type("Case", (), {"name": "case 1"})(), {"initial trajectory": (0.3, 1.5)})
    fig.canvas.draw()
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels() if t.get_text()]
    assert labels and all("$" not in label and "times" not in label and "10^" not in label for label in labels), labels
    assert {"0.2", "0.5", "1"} <= {t.get_text() for t in ax.get_xticklabels()}


def test_figures_are_written_at_200_dpi_with_an_svg_beside(tmp_path, cases):
    case = cases[0]
    written = plot_crank_angles(tmp_path / "angles.png", case, {"initial": case.initial_trajectory()})
    assert written == [tmp_path / "angles.png", tmp_path / "angles.svg"]
    dpi = Image.open(written[0]).info["dpi"]
    assert min(dpi) >= 150 and round(dpi[0]) == 200
    assert written[1].read_text().lstrip().startswith("<?xml") and "<svg" in written[1].read_text()[:1000]
    study = {
        "measure": "absolute",
        "epsilon_constraint": {"T": [0.2, 1.0], "E": [2.0, 0.9]},
        "nsga2": {"T": [0.2, 1.0], "E": [2.1, 0.9]},
        "time_scaling": {"T": [0.2, 1.0], "E": [2.5, 1.0]},
    }
    front = plot_front(tmp_path / "front.png", study, case, {})
    assert front[1].is_file() and round(Image.open(front[0]).info["dpi"][0]) == 200


def test_the_svg_is_drawn_with_the_layout_of_the_png(tmp_path, cases):
    """Constrained layout runs once per figure, for the PNG (laying out again for the SVG costs as
    much as drawing it); the SVG keeps the axes where the PNG has them, and the figure keeps its
    layout engine."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    from capaman_sim import fileio
    from validate.plots import DPI, RC

    case = cases[0]
    shown = {"initial": case.initial_trajectory()}
    both = crank_angles_figure(case, shown)
    plot_path = tmp_path / "angles.png"
    save_figure(both, plot_path)  # the PNG, then the SVG
    png_only = crank_angles_figure(case, shown)
    with mpl.rc_context(RC):
        fileio.save_figure(png_only, tmp_path / "png_only.png", dpi=DPI)
    assert [ax.get_position().bounds for ax in both.axes] == [ax.get_position().bounds for ax in png_only.axes]
    assert isinstance(both.get_layout_engine(), ConstrainedLayoutEngine)
