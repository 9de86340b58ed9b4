"""External disturbances on N airframes: the paper's white-noise torque and wind.

The paper (Sec. V) destabilises the vehicle with white noise of mean 0 and standard
deviation 1 "at time 1 sec in the roll channel", in the angular-acceleration disturbance d
of Eq 11-14. Here it is a torque ``I_axis * (mean + sigma * N(0, 1))`` about one body axis,
redrawn every physics step and held over it, so the disturbance angular acceleration has
exactly the paper's statistics at the simulation's sample rate.

Wind is the velocity of the air that the airframe's drag acts against: a constant NED
vector plus gusts, each axis a first-order Gauss-Markov process (exponentially correlated
noise, the simplest Dryden-like model) with its own standard deviation and one time
constant. The gusts start from their stationary distribution, so their statistics hold
from the first step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from common.compiled import kernel
from sim.airframe import AirframeParams, ExternalLoads

Channel = Literal["roll", "pitch", "yaw"]
_AXIS: dict[str, int] = {"roll": 0, "pitch": 1, "yaw": 2}


@dataclass(frozen=True)
class DisturbanceParams:
    """What disturbs the vehicles.

    The white-noise torque acts about ``channel`` (body x, y or z; ``None`` for none) from
    ``start_time_s`` (s of simulated time; ``None`` keeps it off) with ``mean`` and
    ``sigma`` in rad/s^2 of angular acceleration. ``wind_ned`` is the mean air velocity,
    m/s, NED: (3,), or (N, 3) for a wind per vehicle; ``gust_std`` the gust standard
    deviation per NED axis, m/s: a scalar for all three, (3,), or (N, 3) per vehicle;
    ``gust_time_constant_s`` their correlation time, s.
    """

    channel: Channel | None = "roll"
    sigma: float = 1.0  # rad/s^2
    mean: float = 0.0  # rad/s^2
    start_time_s: float | None = None
    wind_ned: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)  # m/s
    gust_std: float | tuple[float, float, float] | np.ndarray = 0.0  # m/s
    gust_time_constant_s: float = 2.0  # s

    def __post_init__(self) -> None:
        if self.channel is not None and self.channel not in _AXIS:
            raise ValueError(f"channel must be one of {sorted(_AXIS)} or None: {self.channel!r}")
        if self.gust_time_constant_s <= 0.0:
            raise ValueError("gust_time_constant_s must be positive")

    @classmethod
    def paper_scenario(cls) -> DisturbanceParams:
        """Sec. V: white noise, mean 0, sigma 1 rad/s^2, in roll from t = 1 s; no wind."""
        return cls(channel="roll", sigma=1.0, mean=0.0, start_time_s=1.0)

    @property
    def torque_enabled(self) -> bool:
        return self.channel is not None and self.start_time_s is not None


class Disturbances:
    """Disturbance loads of ``n`` vehicles, drawn from ``rng`` (same seed, same loads).

    With ``shared_noise`` every vehicle gets the same draws (common random numbers).
    """

    def __init__(
        self,
        n: int,
        params: DisturbanceParams | None = None,
        airframe_params: AirframeParams | None = None,
        rng: np.random.Generator | None = None,
        shared_noise: bool = False,
    ) -> None:
        self.n = n
        self._draw_rows = 1 if shared_noise else n
        self.params = params if params is not None else DisturbanceParams()
        airframe_params = airframe_params if airframe_params is not None else AirframeParams()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        p = self.params
        self._inertia = np.asarray(airframe_params.inertia, dtype=float)
        #: Mean wind and gust standard deviation of each vehicle, m/s NED, (N, 3).
        self.wind_mean = _per_vehicle(p.wind_ned, n, "wind_ned")
        self.gust_std = _per_vehicle(p.gust_std, n, "gust_std")
        self._gusty = bool(np.any(self.gust_std > 0.0))
        self._gust_dt = self._gust_decay = 0.0
        #: Each vehicle's gust drive per step of ``prepare_gusts``'s dt, m/s NED, (N, 3).
        self.gust_drive = np.zeros((n, 3))
        self.gust_ned = (
            self.gust_std * self.rng.standard_normal((self._draw_rows, 3)) * np.ones((n, 1))
            if self._gusty
            else np.zeros((n, 3))
        )

    def prepare_gusts(self, dt: float) -> None:
        """Set the gust recursion's coefficients for steps of ``dt`` (s)."""
        # Exact discretisation of d(gust)/dt = -gust/T + white noise: stationary std holds
        # for any dt.
        if dt != self._gust_dt:
            a = np.exp(-dt / self.params.gust_time_constant_s)
            self._gust_dt, self._gust_decay = dt, a
            self.gust_drive[:] = np.sqrt(1.0 - a * a) * self.gust_std

    @property
    def gusty(self) -> bool:
        """Some vehicle has gusts: every step draws three numbers per vehicle for them."""
        return self._gusty

    @property
    def calm(self) -> bool:
        """No disturbance torque, no wind and no gusts: the loads are zero every step."""
        return not self.params.torque_enabled and not self.wind_mean.any() and not self._gusty

    def packed_params(self, dt: float) -> np.ndarray:
        """The disturbances of steps of ``dt`` (s) for ``loads_into`` (``DIST_*`` layout),
        but for the per-vehicle ``wind_mean`` and ``gust_drive``."""
        self.prepare_gusts(dt)
        p = self.params
        axis = _AXIS.get(p.channel, 0) if p.channel is not None else 0
        out = np.zeros(DIST_SIZE)
        out[DIST_TORQUE_ON] = p.torque_enabled
        out[DIST_TORQUE_START] = p.start_time_s if p.torque_enabled else 0.0
        out[DIST_AXIS] = axis
        out[DIST_INERTIA] = self._inertia[axis]
        out[DIST_MEAN] = p.mean
        out[DIST_SIGMA] = p.sigma
        out[DIST_GUSTY] = self._gusty
        out[DIST_DECAY] = self._gust_decay
        out[DIST_ROWS] = self._draw_rows
        return out

    def draws(self, k0: int, n_steps: int, dt: float) -> int:
        """Normal draws the loads of physics steps ``k0 .. k0 + n_steps - 1`` take."""
        p = self.params
        torque_steps = 0
        if p.torque_enabled:
            start = p.start_time_s
            if k0 * dt >= start:  # the common cases without building the steps' times
                torque_steps = n_steps
            elif (k0 + n_steps - 1) * dt < start:
                torque_steps = 0
            else:
                steps = np.arange(k0, k0 + n_steps)
                torque_steps = int(np.count_nonzero(steps * dt >= start))
        gust_steps = n_steps if self._gusty else 0
        return self._draw_rows * (torque_steps + 3 * gust_steps)

    def loads(self, time_s: float, dt: float) -> ExternalLoads:
        """Loads to hold over the physics step ``[time_s, time_s + dt]`` (s)."""
        p = self.params
        n = self.n
        torque = np.zeros((n, 3))
        if p.torque_enabled and time_s >= p.start_time_s:
            axis = _AXIS[p.channel]
            torque[:, axis] = self._inertia[axis] * (
                p.mean + p.sigma * self.rng.standard_normal(self._draw_rows)
            )
        if self._gusty:
            self.prepare_gusts(dt)
            noise = self.rng.standard_normal((self._draw_rows, 3))
            self.gust_ned = self._gust_decay * self.gust_ned + self.gust_drive * noise
        wind = self.wind_mean + self.gust_ned
        return ExternalLoads(wind_ned=wind, force_ned=np.zeros((n, 3)), torque_body=torque)


def _per_vehicle(value, n: int, name: str) -> np.ndarray:
    """``value`` (a scalar, (3,) or (N, 3)) as an (N, 3) array of its own."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 2 and a.shape != (n, 3):
        raise ValueError(f"{name} per vehicle must be ({n}, 3), got {a.shape}")
    return np.broadcast_to(a, (n, 3)).copy()


# --- compiled: the loads of one step, for the closed-loop step ------------------------------
#: ``Disturbances.packed_params`` layout: torque on, its start (s), body axis, the axis'
#: inertia (kg m^2), mean and sigma (rad/s^2); gusts on, their decay per step; the rows of
#: noise drawn per draw (1: shared).
DIST_TORQUE_ON, DIST_TORQUE_START, DIST_AXIS, DIST_INERTIA, DIST_MEAN, DIST_SIGMA = range(6)
DIST_GUSTY, DIST_DECAY, DIST_ROWS, DIST_SIZE = 6, 7, 8, 9


@kernel
def step_draws(t, dist_p, cursor):  # pragma: no cover - compiled
    """Where the torque and the gust draws of the step starting at ``t`` (s) begin in the
    noise, and the cursor after them (``Disturbances.loads``'s order: torque, then gusts)."""
    rows = int(dist_p[DIST_ROWS])
    c_torque = cursor
    if dist_p[DIST_TORQUE_ON] != 0.0 and t >= dist_p[DIST_TORQUE_START]:
        cursor += rows
    else:
        c_torque = -1
    c_gust = cursor
    if dist_p[DIST_GUSTY] != 0.0:
        cursor += 3 * rows
    return c_torque, c_gust, cursor


@kernel
def step_loads(dist_p):  # pragma: no cover - compiled
    """``Disturbances.packed_params`` as the scalars ``loads_into`` reads, unpacked once per
    step: rows of noise, torque axis, gusts on, gust decay, the axis' inertia, torque mean
    and sigma."""
    return (
        int(dist_p[DIST_ROWS]),
        int(dist_p[DIST_AXIS]),
        dist_p[DIST_GUSTY] != 0.0,
        dist_p[DIST_DECAY],
        dist_p[DIST_INERTIA],
        dist_p[DIST_MEAN],
        dist_p[DIST_SIGMA],
    )


@kernel
def loads_into(b, draw_row, loads, air, noise, c_torque, c_gust, wind, torque):  # pragma: no cover
    """Vehicle ``b``'s wind (m/s, NED) and disturbance torque (N m, FRD) of one step into
    ``wind``/``torque`` (3,), advancing its gust state; ``air`` = (gust, mean wind, gust
    drive), each (N, 3) m/s NED; its draws are row ``draw_row`` of the batch's (``b`` but
    for a part of a batch); ``loads`` from ``step_loads``, ``c_torque``/``c_gust`` from
    ``step_draws`` (-1: no torque this step)."""
    rows, axis, gusty, decay, inertia, mean, sigma = loads
    gust, wind_mean, drive = air
    row = draw_row if rows > 1 else 0
    if c_torque >= 0:
        torque[axis] = inertia * (mean + sigma * noise[c_torque + row])
    for j in range(3):
        if gusty:
            gust[b, j] = decay * gust[b, j] + drive[b, j] * noise[c_gust + 3 * row + j]
        wind[j] = wind_mean[b, j] + gust[b, j]
