"""Figures of a case (matplotlib, PNG): crank angles against time (the paper's Fig. 3, 5, 6, 8, 9)
and the platform centre's path in 3D (Fig. 4, 7), initial against optimised trajectory."""

from __future__ import annotations

import numpy as np

from capaman_sim.kinematics import forward_kinematics


def pyplot():
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_crank_angles(path, case, trajectories: dict, samples: int = 301) -> None:
    """alpha_k(t) in degrees for each labelled trajectory ({label: CubicBSplineTrajectory})."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=False)
    for label, trajectory in trajectories.items():
        grid = trajectory.sample(samples)
        for k in range(3):
            axes[k].plot(grid.t, np.degrees(grid.alpha[:, k]), label=f"{label} (T = {float(trajectory.duration):.3f} s)")
    for k in range(3):
        axes[k].set_title(f"{case.name}: leg {k + 1}")
        axes[k].set_xlabel("t (s)")
        axes[k].set_ylabel(f"alpha_{k + 1} (deg)")
        axes[k].axhline(np.degrees(case.lower[k]), color="0.8", lw=0.8)
        axes[k].axhline(np.degrees(case.upper[k]), color="0.8", lw=0.8)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_platform_path(path, params, case, trajectories: dict, samples: int = 301) -> None:
    """The platform centre P in 3D (mm) along each labelled trajectory."""
    plt = pyplot()
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")
    for label, trajectory in trajectories.items():
        P = 1e3 * forward_kinematics(params, trajectory.sample(samples).alpha).position
        ax.plot(P[:, 0], P[:, 1], P[:, 2], label=label)
        ax.scatter(*P[0], marker="o", color="k")
        ax.scatter(*P[-1], marker="s", color="k")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(f"{case.name}: path of the platform centre P")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
