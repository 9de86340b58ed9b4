"""SDSA stepped from outside (the in-flight autotune's optimiser) is SDSA."""

from __future__ import annotations

import numpy as np

from autopilot.tuning.live_sdsa import LiveSdsa
from autopilot.tuning.sdsa import minimize_sdsa

BOUNDS = [(-2.0, 2.0), (-1.0, 3.0), (0.0, 4.0)]
X0 = np.array([1.5, 2.5, 3.5])


def _f(x: np.ndarray) -> float:
    return float(np.sum((np.asarray(x) - [0.3, 0.7, 1.1]) ** 2))


def test_ask_and_tell_gives_what_minimize_sdsa_gives():
    live = LiveSdsa(BOUNDS, X0, budget=40, seed=5)
    asked = []
    while (x := live.ask()) is not None:
        asked.append(x)
        live.tell(_f(x))
    direct = minimize_sdsa(_f, BOUNDS, x0=X0, seed=5, maxfev=40, n_simplexes=2)
    assert len(asked) == 40
    np.testing.assert_array_equal(asked[0], X0)  # the start is flown first
    assert live.result.fun == direct.fun
    np.testing.assert_array_equal(live.result.x, direct.x)


def test_cancel_ends_the_optimiser_between_candidates():
    live = LiveSdsa(BOUNDS, X0, budget=40, seed=5)
    x = live.ask()
    live.tell(_f(x))
    live.ask()  # a candidate in flight, then the tune is aborted
    live.cancel()
    assert live.result is None
    assert not live._thread.is_alive()
