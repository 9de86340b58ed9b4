"""The one way the project compiles its numerical kernels.

``kernel`` is ``numba.njit`` with the on-disk cache and NumPy's floating-point error model:
a division by zero gives ``inf`` or ``nan`` as NumPy does instead of raising. Besides being
what the flight stack wants (a bad value is caught by the code that reads it, not by an
exception from deep inside a physics step), it removes the error paths that otherwise keep
numba from pruning the reference counting of every array a kernel passes on: in the
closed-loop step, where rows are handed per vehicle to small functions, that counting was
a third of the run time.

Kernels call each other rather than being inlined (``inline="always"``), except small
leaves with one or two callers: each larger kernel is then compiled once, not once per
caller, which keeps a cold start's compilation to under a minute for the same speed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

# nogil: a large batch flies in parts on several threads (``autopilot.closed_loop.loop``).
_DEFAULTS: dict[str, Any] = {"cache": True, "error_model": "numpy", "nogil": True}


def kernel(function: Callable | None = None, **options: Any) -> Any:
    """``@kernel`` or ``@kernel(inline="always", ...)``: compile ``function`` with numba."""
    settings = {**_DEFAULTS, **options}
    if function is None:
        return numba.njit(**settings)
    return numba.njit(**settings)(function)
