"""SDSA on a live vehicle: the optimiser asks for one candidate at a time and waits while
the vehicle flies it.

``minimize_sdsa`` calls its objective and expects the value back; a flight gives the value
seconds of simulated time later, over many navigation ticks. ``LiveSdsa`` runs the
optimiser in a worker thread whose objective hands each candidate to the flight and blocks
until the flight ``tell``-s its score, so the vehicle's loop never waits for the optimiser
beyond the microseconds it takes to propose the next point, and the run is as
deterministic as ``minimize_sdsa`` itself: only one side works at a time.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Sequence

import numpy as np

from autopilot.tuning.sdsa import minimize_sdsa

_DONE = object()
_CANCEL = object()


class _CancelledError(Exception):
    pass


class LiveSdsa:
    """``minimize_sdsa`` over ``bounds`` from ``x0`` with ``budget`` evaluations, stepped
    from outside: ``ask()`` the next candidate, fly it, ``tell(score)``."""

    def __init__(
        self,
        bounds: Sequence[tuple[float, float]],
        x0: np.ndarray,
        budget: int,
        seed: int,
        n_simplexes: int = 2,
    ) -> None:
        self._asks: queue.Queue = queue.Queue(maxsize=1)
        self._answers: queue.Queue = queue.Queue(maxsize=1)
        self.result = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run,
            args=(list(bounds), np.asarray(x0, float), int(budget), int(seed), n_simplexes),
            name="live-sdsa",
            daemon=True,
        )
        self._waiting = False
        self._thread.start()

    def _run(self, bounds, x0, budget, seed, n_simplexes) -> None:
        try:
            self.result = minimize_sdsa(
                self._objective, bounds, x0=x0, seed=seed, maxfev=budget, n_simplexes=n_simplexes
            )
        except _CancelledError:
            pass
        except Exception as exc:  # reported to the flight, which aborts the tune
            self.error = exc
        finally:
            self._asks.put(_DONE)

    def _objective(self, x: np.ndarray) -> float:
        self._asks.put(np.array(x, float))
        answer = self._answers.get()
        if answer is _CANCEL:
            raise _CancelledError
        return float(answer)

    def ask(self) -> np.ndarray | None:
        """The next candidate to fly, or None once the optimiser has finished."""
        item = self._asks.get()
        if item is _DONE:
            self._thread.join()
            return None
        self._waiting = True
        return item

    def tell(self, score: float) -> None:
        """The score of the candidate ``ask`` gave."""
        self._waiting = False
        self._answers.put(score)

    def cancel(self) -> None:
        """Stop the optimiser (its thread ends without another candidate)."""
        if self._waiting:
            self._waiting = False
            self._answers.put(_CANCEL)
        while self._thread.is_alive():
            try:
                if self._asks.get(timeout=1.0) is not _DONE:
                    self._answers.put(_CANCEL)
            except queue.Empty:
                continue
        self._thread.join()
