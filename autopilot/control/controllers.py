"""The controllers of N vehicles: the position cascade, the PIDA loops and the mixer.

From trajectory setpoints (``common.records.TrajectorySetpoints``, the navigator's, or a
batch run's position setpoints), an attitude/altitude setpoint (the paper's scenario 1) or
an offboard attitude or rate setpoint (``VehicleAttitudeSetpoint``,
``VehicleRatesSetpoint``), ``VehicleControllers`` writes each vehicle's control row
(``autopilot.control.attitude_altitude.CTL_*``): the mode of its rotors, the attitude and
altitude setpoint of its PIDA loops and the vertical thrust feed-forward. The horizontal
position cascade runs here, in Python, at the navigation rate (50 Hz); the PIDA loops, the
yaw limit and the mixer run in the compiled closed-loop step at the control rate (250 Hz)
on the rows and on the packed PIDA state held here (``pida_state``, ``pida_gains``).

Units SI, local NED, body FRD, radians; altitude is metres above home, up.
"""

from __future__ import annotations

import numpy as np

from autopilot.control.attitude_altitude import (
    CONTROL_SIZE,
    CTL_FEED_FORWARD,
    CTL_FRACTIONS,
    CTL_MODE,
    CTL_RATE_MODE,
    CTL_RATES,
    CTL_SETPOINT,
    CTL_THRUST,
    MODE_ALTITUDE,
    MODE_IDLE,
    MODE_OFF,
    MODE_THRUST,
    AttitudeAltitudeSetpoint,
    control_constants,
)
from autopilot.control.mixer import Mixer
from autopilot.control.pida import PIDA, PIDAGains
from autopilot.control.position import (
    SP_ACCEL_DOWN,
    SP_ACCEL_NE,
    SP_HORIZONTAL,
    SP_POSITION,
    SP_SIZE,
    SP_VELOCITY_DOWN,
    SP_VELOCITY_NE,
    SP_YAW,
    HorizontalPositionController,
    PositionGains,
    track_vehicle,
)
from autopilot.control.vehicle_model import VehicleModel
from autopilot.estimation.complementary import VehicleEstimate
from autopilot.params.definitions import CHANNELS
from common.compiled import kernel
from common.records import TrajectorySetpoints, VehicleAttitudeSetpoint, VehicleRatesSetpoint

#: Thrust fraction of each rotor while armed on the ground (PX4's idle spin).
IDLE_THRUST_FRACTION = 0.05
#: How far (rad) an integrated rate setpoint may lead the estimated roll/pitch.
RATE_LEASH_RAD = 0.3


class VehicleControllers:
    """Position cascade, PIDA loops and mixer of ``n`` vehicles (see module docstring).

    ``derivative_on_estimate`` per channel (roll, pitch, yaw, altitude): the derivative and
    acceleration terms act on the estimate alone (setpoint weight 0, see
    ``autopilot.control.pida``); False is Eq 25 on the error.
    """

    def __init__(
        self,
        n: int,
        gains: PIDAGains,
        model: VehicleModel,
        control_dt: float,
        position_dt: float,
        position_gains: PositionGains | None = None,
        derivative_on_estimate: tuple[bool, bool, bool, bool] = (False,) * 4,
        vertical_drag: float = 0.0,
    ) -> None:
        self.n = n
        self.model = model
        self.control_dt = control_dt
        self.position_dt = position_dt
        #: Linear drag along the body z axis (N s/m), for the climb's thrust feed-forward.
        self.vertical_drag = vertical_drag
        self.position = HorizontalPositionController(
            n, position_gains or PositionGains(), model.gravity
        )
        #: The cascade's gains and constants as ``track_vehicle`` takes them.
        self.position_packed = self.position.gains.packed(
            model.gravity, position_dt, model.mass, vertical_drag
        )
        self.mixer = Mixer(model)
        self._pida = _limited_pida(n, gains, model, control_dt)
        #: The PIDA state (N, 4, 5) and gains (N, 4, 8) the compiled step flies.
        self.pida_state = self._pida.packed_state()
        self.pida_gains = self._pida.packed_gains()
        #: One control row per vehicle (``CTL_*``).
        self.rows = np.zeros((n, CONTROL_SIZE))
        #: The control step's constants.
        self.constants = control_constants(
            control_dt, model, IDLE_THRUST_FRACTION, RATE_LEASH_RAD, derivative_on_estimate
        )
        self.derivative_on_estimate = derivative_on_estimate

    # -- configuration --------------------------------------------------------------------

    def set_gains(self, gains: PIDAGains, position_gains: PositionGains | None = None) -> None:
        """New PIDA (and position) gains, keeping the controllers' state."""
        self._pida.set_gains(gains)
        self.pida_gains[...] = self._pida.packed_gains()
        if position_gains is not None:
            self.position.gains = position_gains
            self.position_packed[:] = position_gains.packed(
                self.model.gravity, self.position_dt, self.model.mass, self.vertical_drag
            )

    # -- what the rotors do ---------------------------------------------------------------

    def set_modes(self, modes: np.ndarray) -> None:
        """The rotors' modes (``MODE_*``, (N,)); vehicles that start to fly reset their
        loops, so engaging the controllers gives no kick."""
        modes = np.asarray(modes)
        old = self.rows[:, CTL_MODE]
        if modes.shape != (self.n,):
            modes = np.broadcast_to(modes, (self.n,))
        if (old == modes).all():  # the same modes: nothing starts or stops (every tick)
            return
        starting = (modes >= MODE_ALTITUDE) & (old < MODE_ALTITUDE)
        if starting.any():
            self.reset(starting)
        stopped = modes < MODE_ALTITUDE
        self.rows[stopped, CTL_RATE_MODE] = 0.0
        self.rows[:, CTL_MODE] = modes

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the PIDA and position loops of the vehicles in ``mask`` (all if None)."""
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.pida_state[rows, :, :4] = 0.0
        self.pida_state[rows, :, 4] = 1.0
        self.position.reset(None if mask is None else rows)

    @property
    def modes(self) -> np.ndarray:
        return self.rows[:, CTL_MODE].astype(int)

    @property
    def thrust_fractions(self) -> np.ndarray:
        """The rotors' last thrust fractions (N, 4), 0..1 (``actuator_motors``)."""
        return self.rows[:, CTL_FRACTIONS : CTL_FRACTIONS + 4]

    # -- setpoints ------------------------------------------------------------------------

    def track_attitude_altitude(self, sp: AttitudeAltitudeSetpoint) -> None:
        """Fly roll, pitch, yaw (rad) and altitude above home (m): the paper's loops alone."""
        rows = self.rows
        rows[:, CTL_SETPOINT] = sp.roll
        rows[:, CTL_SETPOINT + 1] = sp.pitch
        rows[:, CTL_SETPOINT + 2] = sp.yaw
        rows[:, CTL_SETPOINT + 3] = sp.altitude
        rows[:, CTL_FEED_FORWARD] = 0.0

    def track_trajectories(self, estimate: VehicleEstimate, sp: TrajectorySetpoints) -> None:
        """One step of the horizontal cascade towards each vehicle's trajectory setpoint,
        its velocity and acceleration the feed-forwards: the PIDA setpoint becomes the
        cascade's roll and pitch, the setpoint's yaw and altitude ``-position_ned[:, 2]``,
        with the climb's thrust feed-forward. A vehicle whose setpoint is not
        ``horizontal`` (no position estimate) holds the attitude level instead."""
        self.track_setpoint_rows(estimate, setpoint_rows(sp, self.n))

    def track_setpoint_rows(self, estimate: VehicleEstimate, rows: np.ndarray) -> None:
        """``track_trajectories`` on setpoints given as rows (N, ``SP_SIZE``), compiled
        (``autopilot.control.position.track_vehicle``)."""
        track_all(
            self.rows, self.position.state, self.position_packed, estimate.position_ned,
            estimate.velocity_ned, estimate.euler, rows,
        )  # fmt: skip

    def track_attitude_setpoint(self, sp: VehicleAttitudeSetpoint) -> None:
        """An offboard attitude setpoint for every vehicle: the PIDA angle loops fly it on
        the setpoint's collective thrust (the rotors' mode becomes ``MODE_THRUST``)."""
        rows = self.rows
        rows[:, CTL_SETPOINT : CTL_SETPOINT + 3] = sp.euler
        self._fly_thrust(sp.thrust, rate_mode=False)

    def track_rates_setpoint(self, estimate: VehicleEstimate, sp: VehicleRatesSetpoint) -> None:
        """An offboard body-rate setpoint for every vehicle: the control step integrates the
        rates into the attitude setpoint, from the estimated attitude when rate control
        begins (else from where the integration is), and the PIDA angle loops fly it on the
        setpoint's collective thrust."""
        rows = self.rows
        starting = rows[:, CTL_RATE_MODE] == 0.0
        rows[starting, CTL_SETPOINT : CTL_SETPOINT + 3] = estimate.euler[starting]
        rows[:, CTL_RATES : CTL_RATES + 3] = sp.rates
        self._fly_thrust(sp.thrust, rate_mode=True)

    def _fly_thrust(self, thrust: float, rate_mode: bool) -> None:
        rows = self.rows
        rows[:, CTL_THRUST] = thrust
        rows[:, CTL_RATE_MODE] = float(rate_mode)
        rows[:, CTL_MODE] = MODE_THRUST
        self.position.reset()

    @property
    def attitude_setpoint(self) -> np.ndarray:
        """What the PIDA loops fly: ``[roll, pitch, yaw, altitude]`` (N, 4), rad and m."""
        return self.rows[:, CTL_SETPOINT : CTL_SETPOINT + 4]


def setpoint_rows(sp: TrajectorySetpoints, n: int) -> np.ndarray:
    """``sp`` as ``track_vehicle``'s setpoint rows (N, ``SP_SIZE``)."""
    return setpoint_rows_into(sp, np.empty((n, SP_SIZE)))


def setpoint_rows_into(sp: TrajectorySetpoints, rows: np.ndarray) -> np.ndarray:
    """``setpoint_rows`` written into ``rows`` (N, ``SP_SIZE``), which it returns."""
    rows[:, SP_POSITION : SP_POSITION + 3] = sp.position_ned
    rows[:, SP_YAW] = sp.yaw
    rows[:, SP_VELOCITY_NE : SP_VELOCITY_NE + 2] = sp.velocity_ne
    rows[:, SP_ACCEL_NE : SP_ACCEL_NE + 2] = 0.0 if sp.accel_ne is None else sp.accel_ne
    rows[:, SP_VELOCITY_DOWN] = sp.velocity_down
    rows[:, SP_ACCEL_DOWN] = sp.accel_down
    rows[:, SP_HORIZONTAL] = sp.horizontal
    return rows


@kernel
def track_all(ctl, state, pg, position, velocity, euler, sp):  # pragma: no cover - compiled
    """``track_vehicle`` for every vehicle, from the estimate's position and velocity
    (N, 3) and Euler angles (N, 3)."""
    est = np.empty(5)
    for b in range(ctl.shape[0]):
        est[0], est[1] = position[b, 0], position[b, 1]
        est[2], est[3] = velocity[b, 0], velocity[b, 1]
        est[4] = euler[b, 2]
        track_vehicle(ctl[b], state[b], pg, est, sp[b])


def vertical_feed_forward(
    mass: float, vertical_drag: float, velocity_down: np.ndarray, accel_down: np.ndarray
) -> np.ndarray:
    """Thrust (N) a setpoint's climb needs beyond hover: ``m a + drag v`` (up), from its
    vertical velocity (m/s) and acceleration (m/s^2), both down.

    Left to the PIDA integrator, a climb winds it up and the vehicle overshoots the
    altitude it stops at; the feed-forward takes that load off it.
    """
    return mass * -accel_down + vertical_drag * -velocity_down


def _limited_pida(n: int, gains: PIDAGains, model: VehicleModel, dt: float) -> PIDA:
    """The four channels' PIDA with the output limits of the airframe's authority: the
    angle channels' torque limits, and the thrust the rotors can add to or take from hover
    for the altitude channel."""
    torque_max = model.torque_limits()
    thrust_max = 4 * model.max_rotor_thrust
    out_max = np.array([*torque_max, thrust_max - model.weight])
    out_min = np.array([*(-torque_max), -model.weight])
    return PIDA(gains, dt, (n, len(CHANNELS)), out_min, out_max)


__all__ = [
    "IDLE_THRUST_FRACTION",
    "MODE_ALTITUDE",
    "MODE_IDLE",
    "MODE_OFF",
    "MODE_THRUST",
    "VehicleControllers",
    "vertical_feed_forward",
]
