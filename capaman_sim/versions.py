"""Versions of Python and of the packages that decide a result, for result files and logs."""

import platform
from importlib import metadata

PACKAGES = (
    "capaman-sim",
    "mujoco",
    "numpy",
    "scipy",
    "pymoo",
    "cma",
    "foxglove-sdk",
    "mcap",
    "jax",
    "jaxlib",
)  # the exact gradients of slsqp


def versions() -> dict:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out
