"""Stochastic Dual Simplex Algorithm (SDSA), a bounded derivative-free global minimiser.

SDSA runs several Nelder-Mead simplexes side by side (two by default, hence "dual") with
randomly drawn operator coefficients and, once per iteration, re-draws the worst vertex of
every simplex from a normal distribution centred on the common centroid of all simplexes
(paper Sec. V, Eq 30-35, Algorithm 1). :func:`minimize_sdsa` offers it behind a
``scipy.optimize``-like interface.

Coordinates
-----------
All the geometry happens in bounds-normalised coordinates ``u = (x - low) / (high - low)``,
the unit box ``[0, 1]^d``. The operators are scale free there, and the Table 1 coefficients
mean the same on every parameter whatever its units. A point that an operator throws out
of the box is *folded* back in by mirror reflection at the faces,
``u -> 1 - |(u mod 2) - 1|`` (a triangle wave), so every candidate lies inside the bounds;
clipping would instead pile the far-flung reflections (alpha up to 9.7) onto the faces,
where vertices clipped to one face leave the simplex a dimension short.
Contraction and shrink points are convex combinations of points already in the box and
need no folding. The final map back to ``x`` is clipped to ``[low, high]`` to absorb
rounding, so ``fun`` never sees a point outside the bounds.

Reading of the paper
--------------------
The paper leaves several points open; this is the reading implemented here.

Nelder-Mead operators (Eq 30-32) on each simplex, following the rules of the simplex
method the paper cites (Rao, *Engineering Optimization*, sec. 6.7). ``x_h`` is the worst
vertex, ``x_l`` the best, ``x0`` the centroid of all vertices but ``x_h``:

* reflection ``x_r = (1 + alpha) x0 - alpha x_h`` (Eq 30);
* if ``f(x_r) < f(x_l)``: expansion ``x_e = gamma x_r + (1 - gamma) x0`` (Eq 31); the better
  of ``x_e`` and ``x_r`` replaces ``x_h``;
* else if ``f(x_r)`` is no better than every vertex other than ``x_h``: contraction
  ``x_c = beta x_t + (1 - beta) x0`` (Eq 32) towards ``x_t``, the *worse* of ``x_r`` and
  ``x_h``; ``x_c`` replaces ``x_h`` unless ``f(x_c) > f(x_t)``, in which case every vertex
  but ``x_l`` moves half way towards ``x_l`` (shrink);
* otherwise ``x_r`` replaces ``x_h``.

The contraction target departs from Rao, who contracts towards the *better* of the two
and so never accepts a point worse than ``x_h``. Contracting towards the worse point
means: when the reflection lands worse than ``x_h``, the simplex tries the shorter step
``x0 + alpha beta (x0 - x_h)`` on the same side and keeps it if it is no worse than the
reflection, a non-monotone move that keeps the simplex travelling. Both rules were run
through ``bench/sdsa_validation.py`` (10 seeds). Without the flat-simplex rebuild below,
Rao's rule stalls early (sphere, d = 5: median 1.3 against 0.015). With the rebuild the
two are close on the sphere and Ackley; towards-the-worse is better on Rosenbrock d = 2, 5
(median 5e-8 and 1.1 against 5e-4 and 2.8) and Rastrigin d = 2, 5 (1.0 and 4.2 against
4.0 and 6.0), Rao's on Rastrigin d = 10 (9 against 16).

One such step per simplex per iteration is the "while" block of Algorithm 1.

Table 1 hyper-parameters. The "_max" names are read as upper limits of coefficients drawn
afresh at random for every simplex and every iteration, which is what makes the simplex
stochastic:

* ``alpha`` is uniform in ``(0, alpha_max]`` (Eq 30 needs ``alpha > 0``);
* ``gamma`` is uniform in ``(1, gamma_max]`` (Eq 31 needs ``gamma > 1``, so the lower end is
  1 and not 0: below 1 the "expansion" would fall back between ``x0`` and ``x_r``);
* ``beta`` is uniform in ``[0, beta_max]`` (Eq 32 allows ``0 <= beta <= 1``);
* ``a_max`` is the largest edge of the initial simplexes, in percent of each bound's width:
  simplex ``s`` is Rao's regular simplex with edge ``a_s`` uniform in ``(0, a_max]`` percent,
  its first vertex at its start point and its axes randomly mirrored. A length of 10.59
  cannot be meant in absolute units for a general optimiser (it depends on the units of
  each parameter), nor in unit-box units (it is ten times the box); 10.59 % of the range is
  the size of a usual Nelder-Mead starting simplex;
* ``i_max`` is the iteration cap (``maxiter``).

Start points (Algorithm 1, "x0 <- random"): uniform in the box; if ``x0`` is given it is the
start point of the first simplex.

Stochastic step (Eq 33-35). Eq 34 *sums* the simplex centroids; a sum of ``n_s`` points in
the box is not a location, so the common centroid is read as their *mean*,
``c = mean_s x0_s``, with ``x0_s`` the centroid of simplex ``s`` without its worst vertex
(the same ``x0`` as Eq 30). Eq 33 writes ``x*_h = x_h + g x0`` with ``g`` "the normal
distribution" of Eq 35, the density of ``N(x0, Sigma)`` with ``Sigma`` "the covariance
matrix of simplexes". Taken literally Eq 33 adds a centroid to a point, which is not a
move; it is read as: the new worst vertex of every simplex is a sample
``x*_h ~ N(c, Sigma)``, with ``Sigma`` the sample covariance of all vertices of all
simplexes pooled. The sample is drawn as ``c + D^T z`` with ``z ~ N(0, I)`` and ``D`` the
centred vertices scaled by ``1/sqrt(N - 1)``, which has covariance exactly ``Sigma`` even
when ``Sigma`` is singular. The re-draw follows the Nelder-Mead step of the same iteration.
The paper's "replaced" is ambiguous about acceptance: ``redraw="if_better"`` (default)
keeps the sample only when it beats the vertex it replaces, ``redraw="always"`` is the
literal Algorithm 1 line ``x_h <- x*_h``. The greedy default does better on most test
functions of ``bench/sdsa_validation.py``. In trials with the re-draw step left out, the
search did much worse on every test function but Rastrigin (about the same there).

"Update simplexes", the last line of Algorithm 1, is not defined in the text. Here it is
where a simplex that has gone flat is rebuilt, an addition to the paper's operators: with
coefficients drawn anywhere in ``(0, 9.7]`` and ``[0, 0.47]`` the simplexes tend to flatten
into a subspace (often tangent to a level set of ``f``) that no operator can leave, and the
search stalls away from any minimum (sphere, d = 10, 2000 evaluations, 10 seeds: median
0.7 without the rebuild, 2e-6 with it). A simplex is flat when the smallest singular value
of its edges from its best vertex is below ``flat_tol`` (1e-3) times the largest; its other
vertices are then replaced by Rao's regular simplex on the best vertex, with an edge equal
to the largest distance from it to the other vertices and randomly mirrored axes.

Evaluations and budget
----------------------
One iteration evaluates, in this order and each as one batch across all simplexes: the
reflections, then the expansions and contractions needed, then the shrink points (only for
simplexes whose contraction failed), then the stochastic re-draws, then the vertices of
rebuilt flat simplexes (if any). The initial vertices of all simplexes form one batch too.
With ``vectorized=True`` each batch is one call of ``fun`` on an array ``(B, d)``;
otherwise ``fun`` is called point by point in the same order, and the result is the same
bit for bit. ``fun`` is never given more than ``maxfev`` points in all: a batch that would
overrun the budget is cut to what is left and the run stops there.
Non-finite values (nan, +inf, -inf) rank as the worst possible value (+inf).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import Bounds, OptimizeResult

A_MAX = 10.5907
"""Table 1: largest initial simplex edge, percent of each bound's width."""
ALPHA_MAX = 9.7323
"""Table 1: largest reflection coefficient."""
GAMMA_MAX = 9.9185
"""Table 1: largest expansion coefficient."""
BETA_MAX = 0.4679
"""Table 1: largest contraction coefficient."""
I_MAX = 979
"""Table 1: iteration cap."""
SHRINK = 0.5
"""Rao's shrink factor towards the best vertex after a failed contraction."""
FLAT_TOL = 1e-3
"""A simplex is rebuilt when its edges' singular values span more than 1 / FLAT_TOL."""

STATUS_TOL = 0
STATUS_MAXFEV = 1
STATUS_MAXITER = 2
STATUS_CALLBACK = 3
_MESSAGES = {
    STATUS_TOL: "Tolerance reached.",
    STATUS_MAXFEV: "Maximum number of function evaluations reached.",
    STATUS_MAXITER: "Maximum number of iterations reached.",
    STATUS_CALLBACK: "Stopped by the callback.",
}

FloatArray = NDArray[np.float64]
BoundsLike = Bounds | Sequence[tuple[float, float]] | ArrayLike


def fold_unit(u: ArrayLike) -> FloatArray:
    """Fold points into the unit box by mirror reflection at its faces.

    ``u`` is any array of normalised coordinates; the result has the same shape, values in
    ``[0, 1]``, and leaves points already inside unchanged.
    """
    return 1.0 - np.abs(np.mod(np.asarray(u, dtype=float), 2.0) - 1.0)


def regular_simplex(d: int, edge: float = 1.0) -> FloatArray:
    """Rao's regular simplex with one vertex at the origin.

    Returns the ``(d + 1, d)`` vertices, first row zero, every edge of length ``edge``.
    """
    p = edge / (d * math.sqrt(2.0)) * (math.sqrt(d + 1.0) + d - 1.0)
    q = edge / (d * math.sqrt(2.0)) * (math.sqrt(d + 1.0) - 1.0)
    verts = np.zeros((d + 1, d))
    verts[1:] = q
    verts[1:][np.diag_indices(d)] = p
    return verts


def draw_coefficients(
    rng: np.random.Generator,
    n: int,
    alpha_max: float = ALPHA_MAX,
    gamma_max: float = GAMMA_MAX,
    beta_max: float = BETA_MAX,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Random operator coefficients for ``n`` simplexes, each an ``(n,)`` array.

    ``alpha`` uniform in ``(0, alpha_max]``, ``gamma`` in ``(1, gamma_max]``, ``beta`` in
    ``[0, beta_max]``.
    """
    # 1 - U[0, 1) is U(0, 1]: the open end sits where Eq 30 and Eq 31 exclude the value.
    alpha = alpha_max * (1.0 - rng.random(n))
    gamma = 1.0 + (gamma_max - 1.0) * (1.0 - rng.random(n))
    beta = beta_max * rng.random(n)
    return alpha, gamma, beta


def worst_and_centroids(vertices: FloatArray, values: FloatArray) -> tuple[NDArray, FloatArray]:
    """Worst vertex index and centroid of the other vertices, for every simplex.

    ``vertices`` is ``(S, d + 1, d)``, ``values`` is ``(S, d + 1)`` (non-finite already
    replaced by +inf). Returns the ``(S,)`` worst indices and the ``(S, d)`` centroids.
    """
    n_s, n_v, _ = vertices.shape
    worst = np.argmax(values, axis=1)
    rows = np.arange(n_s)
    centroids = (vertices.sum(axis=1) - vertices[rows, worst]) / (n_v - 1)
    return worst, centroids


def common_centroid(vertices: FloatArray, values: FloatArray) -> FloatArray:
    """Eq 34 read as a mean: the ``(d,)`` mean over simplexes of their Eq 30 centroids."""
    _, centroids = worst_and_centroids(vertices, values)
    return centroids.mean(axis=0)


def simplex_covariance(vertices: FloatArray) -> FloatArray:
    """Sample covariance ``(d, d)`` of all vertices ``(S, d + 1, d)`` of all simplexes pooled."""
    pooled = vertices.reshape(-1, vertices.shape[-1])
    return np.cov(pooled, rowvar=False, ddof=1).reshape(pooled.shape[1], pooled.shape[1])


def draw_redraws(
    rng: np.random.Generator, vertices: FloatArray, values: FloatArray, n: int | None = None
) -> FloatArray:
    """Eq 33-35: samples of ``N(common_centroid, simplex_covariance)``, one per simplex.

    ``vertices`` ``(S, d + 1, d)`` and ``values`` ``(S, d + 1)`` describe the simplexes in
    normalised coordinates. Returns ``(n, d)`` unfolded samples, ``n = S`` by default.
    """
    pooled = vertices.reshape(-1, vertices.shape[-1])
    # A combination of the centred vertices has exactly the sample covariance, singular or not.
    centred = (pooled - pooled.mean(axis=0)) / math.sqrt(pooled.shape[0] - 1)
    z = rng.standard_normal((vertices.shape[0] if n is None else n, pooled.shape[0]))
    return common_centroid(vertices, values) + z @ centred


def flat_simplexes(vertices: FloatArray, values: FloatArray, tol: float) -> NDArray:
    """Indices of the simplexes that have gone flat.

    ``vertices`` ``(S, d + 1, d)``, ``values`` ``(S, d + 1)``. A simplex is flat when the
    smallest singular value of its edges from the best vertex is below ``tol`` times the
    largest (and the largest is not zero: a simplex shrunk to a point is left alone).
    """
    best = np.argmin(values, axis=1)
    flat = []
    for s in range(vertices.shape[0]):
        edges = np.delete(vertices[s], best[s], axis=0) - vertices[s, best[s]]
        sv = np.linalg.svd(edges, compute_uv=False)
        if sv[0] > 0.0 and sv[-1] < tol * sv[0]:
            flat.append(s)
    return np.array(flat, dtype=int)


def rebuild_simplex(rng: np.random.Generator, vertices: FloatArray, best: int) -> FloatArray:
    """New vertices for a flat simplex: a regular simplex on its best vertex, same size.

    ``vertices`` ``(d + 1, d)`` in normalised coordinates; ``best`` the index of the vertex
    kept. The edge is the largest distance from it to another vertex; the axes are mirrored
    at random. Returns the ``(d, d)`` replacements of the other vertices, in vertex order.
    """
    d = vertices.shape[1]
    edge = float(np.max(np.linalg.norm(vertices - vertices[best], axis=1)))
    mirrors = np.where(rng.random(d) < 0.5, -1.0, 1.0)
    return fold_unit(vertices[best] + edge * mirrors * regular_simplex(d)[1:])


def _parse_bounds(bounds: BoundsLike, x0: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
    if isinstance(bounds, Bounds):
        low = np.atleast_1d(np.asarray(bounds.lb, dtype=float))
        high = np.atleast_1d(np.asarray(bounds.ub, dtype=float))
        low, high = np.broadcast_arrays(low, high)
        if low.size == 1 and x0 is not None:
            n = np.asarray(x0).size
            low, high = np.full(n, low[0]), np.full(n, high[0])
    else:
        pairs = np.asarray(bounds, dtype=float)
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise ValueError("bounds must be a sequence of (low, high) pairs or a Bounds")
        low, high = pairs[:, 0], pairs[:, 1]
    low, high = np.array(low, dtype=float), np.array(high, dtype=float)
    if low.size == 0:
        raise ValueError("bounds must describe at least one parameter")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError("SDSA needs finite bounds on every parameter")
    if np.any(high < low):
        raise ValueError("every bound needs low <= high")
    return low, high


def _make_progress(progress: Any, total: int) -> tuple[Any, bool]:
    """Return (bar or None, whether this function owns it and must close it)."""
    if progress is None or progress is False:
        return None, False
    if progress is True:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return None, False
        return tqdm(total=total, desc="SDSA", unit="eval"), True
    return progress, False


class _Objective:
    """Budgeted, batched evaluation of ``fun`` on normalised points, tracking the best."""

    def __init__(
        self,
        fun: Callable[..., Any],
        args: tuple[Any, ...],
        vectorized: bool,
        low: FloatArray,
        high: FloatArray,
        maxfev: int,
        progress: Any,
    ) -> None:
        self.fun = fun
        self.args = args
        self.vectorized = vectorized
        self.low = low
        self.high = high
        self.width = high - low
        self.maxfev = maxfev
        self.nfev = 0
        self.best_x = low + 0.5 * self.width
        self.best_f = math.inf
        self.progress = progress

    @property
    def remaining(self) -> int:
        return self.maxfev - self.nfev

    def to_x(self, u: FloatArray) -> FloatArray:
        """Map normalised points ``(..., d)`` to the original coordinates, inside the bounds."""
        return np.clip(self.low + u * self.width, self.low, self.high)

    def __call__(self, u: FloatArray) -> FloatArray:
        """Evaluate the rows of ``u`` ``(B, d)`` that the budget allows.

        Returns their ``(k,)`` values, ``k <= B``, non-finite values replaced by +inf.
        """
        k = min(u.shape[0], self.remaining)
        if k <= 0:
            return np.empty(0)
        x = self.to_x(u[:k])
        if self.vectorized:
            raw = np.asarray(self.fun(x.copy(), *self.args), dtype=float).reshape(-1)
            if raw.size != k:
                raise ValueError(
                    f"vectorized fun returned {raw.size} values for {k} points; expected ({k},)"
                )
        else:
            raw = np.empty(k)
            for i in range(k):
                val = np.asarray(self.fun(x[i].copy(), *self.args), dtype=float)
                if val.size != 1:
                    raise ValueError("fun must return a scalar when vectorized=False")
                raw[i] = val.reshape(())
        self.nfev += k
        values = np.where(np.isfinite(raw), raw, math.inf)
        i_best = int(np.argmin(values))
        if values[i_best] < self.best_f or self.nfev == k:
            self.best_f = float(values[i_best])
            self.best_x = x[i_best].copy()
        if self.progress is not None:
            self.progress.update(k)
        return values


def minimize_sdsa(
    fun: Callable[..., Any],
    bounds: BoundsLike,
    *,
    x0: ArrayLike | None = None,
    args: tuple[Any, ...] = (),
    seed: int | np.random.Generator | None = None,
    maxfev: int = 2000,
    maxiter: int = I_MAX,
    n_simplexes: int = 2,
    a_max: float = A_MAX,
    alpha_max: float = ALPHA_MAX,
    gamma_max: float = GAMMA_MAX,
    beta_max: float = BETA_MAX,
    redraw: Literal["if_better", "always"] = "if_better",
    flat_tol: float = FLAT_TOL,
    xatol: float | None = None,
    fatol: float | None = None,
    callback: Callable[[OptimizeResult], Any] | None = None,
    vectorized: bool = False,
    progress: Any = None,
) -> OptimizeResult:
    """Minimise ``fun`` inside ``bounds`` with the Stochastic Dual Simplex Algorithm.

    Parameters
    ----------
    fun
        Objective. With ``vectorized=False``: ``fun(x, *args) -> float`` for ``x`` of shape
        ``(d,)``. With ``vectorized=True``: ``fun(X, *args) -> (B,)`` for ``X`` of shape
        ``(B, d)``, one row per candidate; every batch of one phase of an iteration, across
        all simplexes, arrives in one call. nan and inf rank worst.
    bounds
        ``d`` pairs ``(low, high)`` or a :class:`scipy.optimize.Bounds`; all finite.
    x0
        Optional ``(d,)`` start point of the first simplex (clipped into the bounds); the
        other simplexes start at random.
    args
        Extra positional arguments for ``fun``.
    seed
        Seed or generator for :func:`numpy.random.default_rng`; same seed, same run.
    maxfev
        Hard budget: ``fun`` never sees more than this many points in total.
    maxiter
        Iteration cap, Table 1's ``i_max``.
    n_simplexes
        Number of simplexes run side by side (2 in the paper).
    a_max, alpha_max, gamma_max, beta_max
        Table 1 hyper-parameters; see the module docstring for their meaning here.
    redraw
        ``"if_better"``: a re-drawn worst vertex is kept only if it improves on it;
        ``"always"``: it always replaces it.
    flat_tol
        A simplex whose edges' smallest to largest singular value ratio falls below this is
        rebuilt at the end of the iteration (0 turns the rebuild off).
    xatol, fatol
        Optional tolerance: stop once every vertex of every simplex lies within ``xatol``
        of the best vertex (max-norm, normalised coordinates) and/or the values of all
        vertices span at most ``fatol``; all tolerances given must hold.
    callback
        ``callback(intermediate_result)`` after every iteration, with an
        :class:`~scipy.optimize.OptimizeResult` holding ``x``, ``fun``, ``nit``, ``nfev``;
        returning True (or raising StopIteration) stops the run.
    vectorized
        Whether ``fun`` takes a batch ``(B, d)``; see ``fun``.
    progress
        True for a tqdm bar (if tqdm is installed), or any object with ``update(n)``, told
        the number of evaluations done after every batch.

    Returns
    -------
    OptimizeResult
        ``x`` ``(d,)`` the best point evaluated and ``fun`` its value; ``nfev``, ``nit``,
        ``status``, ``message``; ``success`` is True when a finite value was found;
        ``history`` ``(nit + 1,)`` the best value after the initial simplexes (index 0) and
        after every iteration, with ``history_nfev`` the evaluation counts at those moments;
        ``simplexes`` ``(n_simplexes, d + 1, d)`` and ``simplex_values`` the final vertices
        in the original coordinates and their values.
    """
    low, high = _parse_bounds(bounds, x0)
    _check_options(
        maxfev, maxiter, n_simplexes, a_max, alpha_max, gamma_max, beta_max, flat_tol, redraw
    )
    settings = _Settings(
        maxiter, alpha_max, gamma_max, beta_max, redraw, flat_tol, xatol, fatol, callback
    )
    rng = np.random.default_rng(seed)
    bar, own_bar = _make_progress(progress, maxfev)
    obj = _Objective(fun, tuple(args), vectorized, low, high, int(maxfev), bar)
    state = _Simplexes(_initial_vertices(rng, int(n_simplexes), x0, low, high, a_max))
    status = _run(state, obj, rng, settings)
    if own_bar:
        bar.close()
    return state.result(obj, status)


def _check_options(
    maxfev: int,
    maxiter: int,
    n_simplexes: int,
    a_max: float,
    alpha_max: float,
    gamma_max: float,
    beta_max: float,
    flat_tol: float,
    redraw: str,
) -> None:
    """Raise ValueError for options outside their ranges (see :func:`minimize_sdsa`)."""
    if maxfev < 1:
        raise ValueError("maxfev must be at least 1")
    if maxiter < 0:
        raise ValueError("maxiter must be non-negative")
    if n_simplexes < 1:
        raise ValueError("n_simplexes must be at least 1")
    if not (a_max > 0 and alpha_max > 0 and gamma_max > 1 and 0 <= beta_max <= 1):
        raise ValueError("need a_max > 0, alpha_max > 0, gamma_max > 1, 0 <= beta_max <= 1")
    if flat_tol < 0:
        raise ValueError("flat_tol must be non-negative")
    if redraw not in ("if_better", "always"):
        raise ValueError("redraw must be 'if_better' or 'always'")


@dataclass(frozen=True)
class _Settings:
    """The options of :func:`minimize_sdsa` that steer the iterations."""

    maxiter: int
    alpha_max: float
    gamma_max: float
    beta_max: float
    redraw: Literal["if_better", "always"]
    flat_tol: float
    xatol: float | None
    fatol: float | None
    callback: Callable[[OptimizeResult], Any] | None


@dataclass
class _Simplexes:
    """The simplexes of a run in normalised coordinates, and the run's bookkeeping."""

    vertices: FloatArray
    """``(S, d + 1, d)`` vertices of the ``S`` simplexes."""
    values: FloatArray = field(init=False)
    """``(S, d + 1)`` their values, +inf until evaluated."""
    nit: int = 0
    history: list[float] = field(default_factory=list)
    """Best value after the initial simplexes and after every iteration."""
    history_nfev: list[int] = field(default_factory=list)
    """Evaluation counts at the moments of ``history``."""

    def __post_init__(self) -> None:
        self.values = np.full(self.vertices.shape[:2], math.inf)

    @property
    def n_simplexes(self) -> int:
        return self.vertices.shape[0]

    @property
    def dim(self) -> int:
        return self.vertices.shape[2]

    @property
    def rows(self) -> NDArray:
        """``(S,)`` simplex indices, to pick one vertex per simplex."""
        return np.arange(self.n_simplexes)

    def record(self, obj: _Objective) -> None:
        self.history.append(obj.best_f)
        self.history_nfev.append(obj.nfev)

    def evaluate_initial(self, obj: _Objective) -> bool:
        """Evaluate all vertices as one batch; False when the budget cut the batch."""
        points = self.vertices.reshape(-1, self.dim)
        got = obj(points)
        self.values.reshape(-1)[: got.size] = got
        self.record(obj)
        return got.size == points.shape[0]

    def replace_all_but(
        self, simplexes: NDArray, keep: NDArray, points: list[FloatArray], values: FloatArray
    ) -> None:
        """Replace every vertex but ``keep[j]`` of simplex ``simplexes[j]`` by ``points[j]``.

        ``points[j]`` is ``(d, d)`` in vertex order; ``values`` holds their ``d`` values per
        simplex, one after the other.
        """
        d = self.dim
        for j, (s, b) in enumerate(zip(simplexes, keep, strict=True)):
            mask = np.arange(d + 1) != b
            self.vertices[s, mask] = points[j]
            self.values[s, mask] = values[j * d : (j + 1) * d]

    def result(self, obj: _Objective, status: int) -> OptimizeResult:
        return OptimizeResult(
            x=obj.best_x.copy(),
            fun=obj.best_f,
            nfev=obj.nfev,
            nit=self.nit,
            status=status,
            success=bool(np.isfinite(obj.best_f)),
            message=_MESSAGES[status],
            history=np.array(self.history),
            history_nfev=np.array(self.history_nfev, dtype=int),
            simplexes=obj.to_x(self.vertices),
            simplex_values=self.values.copy(),
        )


def _initial_vertices(
    rng: np.random.Generator,
    n_s: int,
    x0: ArrayLike | None,
    low: FloatArray,
    high: FloatArray,
    a_max: float,
) -> FloatArray:
    """The ``(n_s, d + 1, d)`` normalised vertices of the initial regular simplexes.

    Start points uniform in the box (``x0``, if given, for the first simplex), edges
    uniform in ``(0, a_max]`` percent of the box, axes mirrored at random.
    """
    d = low.size
    starts = rng.random((n_s, d))
    if x0 is not None:
        x0_arr = np.asarray(x0, dtype=float).reshape(-1)
        if x0_arr.size != d:
            raise ValueError(f"x0 has {x0_arr.size} entries, bounds {d}")
        width = high - low
        u0 = np.divide(x0_arr - low, width, out=np.zeros(d), where=width > 0)
        starts[0] = np.clip(u0, 0.0, 1.0)
    edges = a_max / 100.0 * (1.0 - rng.random(n_s))
    mirrors = np.where(rng.random((n_s, d)) < 0.5, -1.0, 1.0)
    shape = regular_simplex(d)
    return fold_unit(starts[:, None, :] + edges[:, None, None] * mirrors[:, None, :] * shape[None])


def _run(state: _Simplexes, obj: _Objective, rng: np.random.Generator, settings: _Settings) -> int:
    """Evaluate the initial simplexes, then iterate until a stop; returns the status."""
    if not state.evaluate_initial(obj):
        return STATUS_MAXFEV
    for _ in range(settings.maxiter):
        if obj.remaining <= 0:
            return STATUS_MAXFEV
        state.nit += 1
        cut = _iteration(state, obj, rng, settings)
        state.record(obj)
        if _report_iteration(state, obj, settings.callback):
            return STATUS_CALLBACK
        if cut:
            return STATUS_MAXFEV
        if _converged(state.vertices, state.values, settings.xatol, settings.fatol):
            return STATUS_TOL
    return STATUS_MAXITER


def _iteration(
    state: _Simplexes, obj: _Objective, rng: np.random.Generator, settings: _Settings
) -> bool:
    """One iteration of Algorithm 1; True when the budget cut it short."""
    alpha, gamma, beta = draw_coefficients(
        rng, state.n_simplexes, settings.alpha_max, settings.gamma_max, settings.beta_max
    )
    if _nelder_mead_step(state, obj, alpha, gamma, beta):
        return True
    if _redraw_worst(state, obj, rng, settings.redraw):
        return True
    return bool(settings.flat_tol) and _rebuild_flat(state, obj, rng, settings.flat_tol)


def _report_iteration(
    state: _Simplexes, obj: _Objective, callback: Callable[[OptimizeResult], Any] | None
) -> bool:
    """Show the best value on the progress bar and call ``callback``; True to stop."""
    bar = obj.progress
    if bar is not None and hasattr(bar, "set_postfix"):
        bar.set_postfix(best=obj.best_f, refresh=False)
    if callback is None:
        return False
    inter = OptimizeResult(x=obj.best_x.copy(), fun=obj.best_f, nit=state.nit, nfev=obj.nfev)
    try:
        stop = callback(inter)
    except StopIteration:
        stop = True
    return bool(stop)


@dataclass(frozen=True)
class _Reflection:
    """Eq 30 for every simplex: the reflected points and what the later operators need."""

    worst: NDArray
    """``(S,)`` index of the worst vertex ``x_h`` of every simplex."""
    centroids: FloatArray
    """``(S, d)`` centroid ``x0`` of the other vertices."""
    x_worst: FloatArray
    """``(S, d)`` the worst vertices."""
    f_worst: FloatArray
    """``(S,)`` values of the worst vertices."""
    f_best: FloatArray
    """``(S,)`` values of the best vertices."""
    f_second: FloatArray
    """``(S,)`` the largest value among the vertices other than ``x_h``."""
    x_raw: FloatArray
    """``(S, d)`` reflected points before folding, the base of the expansion."""
    x: FloatArray
    """``(S, d)`` reflected points folded into the box."""
    f: FloatArray
    """``(S,)`` values of ``x``."""


def _nelder_mead_step(
    state: _Simplexes, obj: _Objective, alpha: FloatArray, gamma: FloatArray, beta: FloatArray
) -> bool:
    """Eq 30-32 and the shrink on every simplex; True when the budget cut it short."""
    ref = _reflect(state, obj, alpha)
    if ref is None:
        return True
    expand = ref.f < ref.f_best
    contract = ~expand & (ref.f >= ref.f_second)
    accept = ~expand & ~contract
    state.vertices[accept, ref.worst[accept]] = ref.x[accept]
    state.values[accept, ref.worst[accept]] = ref.f[accept]
    shrink = _expand_or_contract(state, obj, ref, expand, contract, gamma, beta)
    if shrink is None:
        return True
    return _shrink(state, obj, np.flatnonzero(shrink))


def _reflect(state: _Simplexes, obj: _Objective, alpha: FloatArray) -> _Reflection | None:
    """Reflect the worst vertex of every simplex, one batch; None when the budget cut it."""
    vertices, values, rows = state.vertices, state.values, state.rows
    worst, cen = worst_and_centroids(vertices, values)
    f_worst = values[rows, worst]
    f_best = values.min(axis=1)
    others = values.copy()
    others[rows, worst] = -math.inf
    f_second = others.max(axis=1)
    x_worst = vertices[rows, worst].copy()
    x_raw = (1.0 + alpha[:, None]) * cen - alpha[:, None] * x_worst
    x = fold_unit(x_raw)
    f = obj(x)
    if f.size < state.n_simplexes:
        return None
    return _Reflection(
        worst=worst,
        centroids=cen,
        x_worst=x_worst,
        f_worst=f_worst,
        f_best=f_best,
        f_second=f_second,
        x_raw=x_raw,
        x=x,
        f=f,
    )


def _expand_or_contract(
    state: _Simplexes,
    obj: _Objective,
    ref: _Reflection,
    expand: NDArray,
    contract: NDArray,
    gamma: FloatArray,
    beta: FloatArray,
) -> NDArray | None:
    """Eq 31 and Eq 32 where called for, one batch in simplex order.

    Returns the ``(S,)`` mask of the simplexes whose contraction failed and must shrink,
    or None when the budget cut the batch.
    """
    # Contraction heads for the worse of the reflected and the worst vertex.
    to_ref = ref.f >= ref.f_worst
    target = np.where(to_ref[:, None], ref.x, ref.x_worst)
    f_target = np.where(to_ref, ref.f, ref.f_worst)
    x_exp = fold_unit(gamma[:, None] * ref.x_raw + (1.0 - gamma[:, None]) * ref.centroids)
    x_con = beta[:, None] * target + (1.0 - beta[:, None]) * ref.centroids
    idx = np.flatnonzero(expand | contract)
    cand = np.where(expand[:, None], x_exp, x_con)[idx]
    f = obj(cand)
    if f.size < idx.size:
        return None
    vertices, values = state.vertices, state.values
    shrink = np.zeros(state.n_simplexes, dtype=bool)
    for j, s in enumerate(idx):
        h = ref.worst[s]
        if expand[s]:
            if f[j] < ref.f[s]:
                vertices[s, h], values[s, h] = cand[j], f[j]
            else:
                vertices[s, h], values[s, h] = ref.x[s], ref.f[s]
        elif f[j] <= f_target[s]:
            vertices[s, h], values[s, h] = cand[j], f[j]
        else:
            shrink[s] = True
    return shrink


def _shrink(state: _Simplexes, obj: _Objective, simplexes: NDArray) -> bool:
    """Shrink the given simplexes towards their best vertex, one batch; True if cut."""
    if not simplexes.size:
        return False
    d = state.dim
    keep = np.argmin(state.values[simplexes], axis=1)
    moved = []
    for s, b in zip(simplexes, keep, strict=True):
        mask = np.arange(d + 1) != b
        best = state.vertices[s, b]
        moved.append(best + SHRINK * (state.vertices[s, mask] - best))
    f = obj(np.concatenate(moved))
    if f.size < simplexes.size * d:
        return True
    state.replace_all_but(simplexes, keep, moved, f)
    return False


def _redraw_worst(
    state: _Simplexes, obj: _Objective, rng: np.random.Generator, redraw: str
) -> bool:
    """Eq 33-35: re-draw the worst vertex of every simplex, one batch; True if cut."""
    vertices, values, rows = state.vertices, state.values, state.rows
    x_new = fold_unit(draw_redraws(rng, vertices, values))
    worst, _ = worst_and_centroids(vertices, values)
    f_new = obj(x_new)
    if f_new.size < state.n_simplexes:
        return True
    take = np.ones(state.n_simplexes, dtype=bool)
    if redraw == "if_better":
        take = f_new < values[rows, worst]
    vertices[take, worst[take]] = x_new[take]
    values[take, worst[take]] = f_new[take]
    return False


def _rebuild_flat(
    state: _Simplexes, obj: _Objective, rng: np.random.Generator, flat_tol: float
) -> bool:
    """Algorithm 1's "update simplexes": rebuild the flat ones; True if cut."""
    flat = flat_simplexes(state.vertices, state.values, flat_tol)
    if not flat.size:
        return False
    keep = np.argmin(state.values[flat], axis=1)
    rebuilt = [
        rebuild_simplex(rng, state.vertices[s], int(b)) for s, b in zip(flat, keep, strict=True)
    ]
    f = obj(np.concatenate(rebuilt))
    if f.size < flat.size * state.dim:
        return True
    state.replace_all_but(flat, keep, rebuilt, f)
    return False


def _converged(
    vertices: FloatArray, values: FloatArray, xatol: float | None, fatol: float | None
) -> bool:
    if xatol is None and fatol is None:
        return False
    ok = True
    if xatol is not None:
        best = np.unravel_index(np.argmin(values), values.shape)
        ok &= bool(np.max(np.abs(vertices - vertices[best])) <= xatol)
    if fatol is not None:
        ok &= bool(np.max(values) - np.min(values) <= fatol)
    return ok
