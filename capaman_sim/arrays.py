"""The array namespace the analytic core computes in, and the two guarded operations that keep its
derivatives finite.

The hot path (spline sampling, closed-form kinematics, Newton-Euler, energy) is written once
against the Python Array API standard (2024.12): every function takes its namespace ``xp`` from
its inputs with :func:`namespace`. numpy arrays (and lists, scalars) give ``numpy`` itself, so the
numpy path is this very code with no wrapper in between (numpy >= 2 implements the standard in
its main namespace); JAX arrays and tracers give ``jax.numpy``, which is how ``optimize.gradients``
differentiates the same equations. A five-line lookup rather than ``array-api-compat``: the
package requires numpy >= 2, whose namespace needs no compatibility layer, and that layer's numpy
wrapper costs about 60 us a call (10 % of a single trajectory's evaluation).

The core uses only what the standard provides (``stack``, ``moveaxis``, ``reshape``, ``take``,
``where``, ``sum``, ``tensordot``, ``matmul``, the element-wise functions; ``x[i, ...]`` rather
than the flat ``x[i]`` of numpy on arrays of several axes), no in-place writes, no boolean indexing
and no data-dependent shapes or Python branches on the traced path: ``tests/test_array_api.py``
runs it on ``array_api_strict``, the standard's reference implementation. Checks that raise on bad
input run on concrete (numpy) arrays only, after the computation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The static type of an array the core computes on: a numpy array, a JAX array or tracer, or an
#: ``array_api_strict`` array. The Array API standard defines no static type that numpy and JAX
#: share, so it is ``Any``, defined once here: an annotation ``Array`` says "an array of the
#: caller's namespace" where ``np.ndarray`` would be false for JAX.
Array = Any


def namespace(*arrays):
    """The namespace of the first argument that is an array of another library than numpy
    (``x.__array_namespace__()``), else ``numpy``."""
    for x in arrays:
        if isinstance(x, (np.ndarray, np.generic)):
            continue
        get = getattr(x, "__array_namespace__", None)
        if get is not None:
            return get()
    return np


def safe_sqrt(xp, x):
    """sqrt(x) where x > 0, else 0: the 'double where', so that neither the value nor the
    derivative is NaN where x <= 0 (a sample outside the workspace, whose ``valid`` is False)."""
    positive = x > 0.0
    return xp.where(positive, xp.sqrt(xp.where(positive, x, 1.0)), 0.0)


def safe_reciprocal(xp, x, ok):
    """1 / x where ``ok``, else 0, with a finite derivative on both branches (a singular pose,
    whose ``valid`` is False)."""
    return xp.where(ok, 1.0 / xp.where(ok, x, 1.0), 0.0)
