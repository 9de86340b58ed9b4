"""Every parameter the vehicle has, with default, range, unit and meaning.

The registry's PIDA defaults are the hand design the tuner starts from (``INITIAL_GAINS``);
the gains the vehicle flies are the tuner's, in its airframe file
(``autopilot.params.airframe``). The MPC_* and MC_AT_* names and meanings are PX4's.
"""

from __future__ import annotations

from autopilot.params import px4_facts
from autopilot.params.registry import ParamDef, ParamRegistry, ParamType

#: Channels of the paper's controller, in the order of Table 3.
CHANNELS = ("roll", "pitch", "yaw", "altitude")
_PREFIX = {"roll": "PIDA_ROLL", "pitch": "PIDA_PITCH", "yaw": "PIDA_YAW", "altitude": "PIDA_ALT"}
GAIN_TERMS = ("KP", "KI", "KD", "KA", "TF")

_UNITS = {
    "roll": ("N m/rad", "N m/(rad s)", "N m s/rad", "N m s^2/rad"),
    "pitch": ("N m/rad", "N m/(rad s)", "N m s/rad", "N m s^2/rad"),
    "yaw": ("N m/rad", "N m/(rad s)", "N m s/rad", "N m s^2/rad"),
    "altitude": ("N/m", "N/(m s)", "N s/m", "N s^2/m"),
}

#: Where the tuner starts: a hand design from the linearised airframe, PD poles at about
#: 8 rad/s (damping 0.8) for the angles and 1.5 rad/s for altitude; kp, ki, kd, ka, Tf.
INITIAL_GAINS: dict[str, tuple[float, float, float, float, float]] = {
    "roll": (1.46, 0.3, 0.29, 0.005, 0.01),
    "pitch": (1.98, 0.4, 0.40, 0.007, 0.01),
    "yaw": (2.8, 0.5, 0.56, 0.01, 0.01),
    "altitude": (1.8, 0.3, 1.9, 0.05, 0.05),
}

#: Table 3 of the paper (ki, kd, ka, Tf per channel); it gives no kp. These gains belong to
#: the authors' Simulink model and are reported, not used.
PAPER_TABLE3: dict[str, tuple[float, float, float, float]] = {
    "roll": (0.1436, 6.5097, 0.5772, 0.0437),
    "pitch": (3.6869, 21.2743, 0.3429, 0.0331),
    "yaw": (0.0437, 29.9872, 23.5238, 0.0117),
    "altitude": (1.00, 11.4676, 7.5114, 0.3752),
}

#: Ranges searched by the tuner and accepted by the registry: kp, ki, kd, ka, Tf.
GAIN_RANGES = {
    "roll": ((0.0, 20.0), (0.0, 10.0), (0.0, 5.0), (0.0, 0.5), (0.004, 0.2)),
    "pitch": ((0.0, 20.0), (0.0, 10.0), (0.0, 5.0), (0.0, 0.5), (0.004, 0.2)),
    "yaw": ((0.0, 20.0), (0.0, 10.0), (0.0, 5.0), (0.0, 0.5), (0.004, 0.2)),
    "altitude": ((0.0, 20.0), (0.0, 10.0), (0.0, 20.0), (0.0, 5.0), (0.004, 1.0)),
}


def gain_param_name(channel: str, term: str) -> str:
    """``PIDA_ROLL_KP`` and so on."""
    return f"{_PREFIX[channel]}_{term}"


def _pida_definitions() -> list[ParamDef]:
    defs = []
    names = ("proportional", "integral", "derivative", "acceleration (second derivative)")
    for ch in CHANNELS:
        units = (*_UNITS[ch], "s")
        for k, term in enumerate(GAIN_TERMS):
            lo, hi = GAIN_RANGES[ch][k]
            what = f"{names[k]} gain" if k < 4 else "derivative filter time constant Tf"
            defs.append(
                ParamDef(
                    gain_param_name(ch, term),
                    INITIAL_GAINS[ch][k],
                    lo,
                    hi,
                    f"PIDA {ch} channel: {what} (Eq 25)",
                    units[k],
                )
            )
    return defs


#: Bits of ``PIDA_D_ON_EST``, one per channel of ``CHANNELS``.
D_ON_EST_BITS = {"roll": 1, "pitch": 2, "yaw": 4, "altitude": 8}


def derivative_on_estimate(params: ParamRegistry) -> tuple[bool, bool, bool, bool]:
    """Per channel (roll, pitch, yaw, altitude): whether ``PIDA_D_ON_EST`` puts its
    derivative and acceleration terms on the estimate alone (setpoint weight 0)."""
    bits = int(params["PIDA_D_ON_EST"])
    return tuple(bool(bits & D_ON_EST_BITS[ch]) for ch in CHANNELS)


def _position_definitions() -> list[ParamDef]:
    return [
        ParamDef(
            "PIDA_D_ON_EST",
            0,
            0,
            15,
            "PIDA channels whose derivative terms act on the estimate alone (setpoint "
            "weight 0), bits: 1 roll, 2 pitch, 4 yaw, 8 altitude; 0 is Eq 25 on the error",
            "",
            ParamType.INT32,
        ),
        ParamDef("MPC_XY_P", 0.95, 0.0, 2.0, "Horizontal position gain", "1/s"),
        ParamDef("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "Horizontal velocity P gain", "1/s"),
        ParamDef("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "Horizontal velocity I gain", "1/s^2"),
        ParamDef("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "Horizontal velocity D gain", "-"),
        ParamDef("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0, "Maximum horizontal velocity", "m/s"),
        ParamDef("MPC_XY_CRUISE", 5.0, 3.0, 20.0, "Default horizontal velocity", "m/s"),
        ParamDef("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "Maximum tilt angle in air", "deg"),
        ParamDef("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "Maximum climb rate", "m/s"),
        ParamDef("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "Maximum descent rate", "m/s"),
        ParamDef("MAV_SYS_ID", 1, 1, 250, "MAVLink system id", "", ParamType.INT32),
    ]


def _vehicle_definitions() -> list[ParamDef]:
    """PX4 parameters the vehicle process flies by, or that MAVSDK and QGC read."""
    i32 = ParamType.INT32
    return [
        ParamDef("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "Takeoff altitude above home", "m"),
        ParamDef("MPC_TKO_SPEED", 1.5, 1.0, 5.0, "Takeoff climb rate", "m/s"),
        ParamDef("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "Descent rate in auto modes", "m/s"),
        ParamDef("MPC_LAND_SPEED", 0.7, 0.6, 2.0, "Landing descent rate", "m/s"),
        ParamDef("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "Return altitude above home", "m"),
        ParamDef(
            "RTL_TYPE",
            0,
            0,
            6,
            "Return type: 0 and 3 closest of home and rally points, 1 closest rally point;"
            " the mission-path types (2, 4-6) return home directly",
            "",
            i32,
        ),
        ParamDef("MC_ORBIT_RAD_MAX", 1000.0, 1.0, 10000.0, "Maximum orbit radius", "m"),
        ParamDef(
            "MC_ORBIT_YAW_MOD",
            0,
            0,
            4,
            "Orbit heading: 0 front to centre, 1 initial heading, 2 uncontrolled, 3 tangent, 4 RC",
            "",
            i32,
        ),
        ParamDef("NAV_ACC_RAD", 2.0, 0.05, 200.0, "Waypoint acceptance radius", "m"),
        ParamDef("NAV_MC_ALT_RAD", 0.8, 0.05, 200.0, "Waypoint altitude acceptance", "m"),
        ParamDef(
            "NAV_DLL_ACT",
            0,
            0,
            6,
            "Data link loss action: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm",
            "",
            i32,
        ),
        ParamDef(
            "COM_DL_LOSS_T",
            10,
            5,
            300,
            "Data link loss time: no ground-station heartbeat for this long",
            "s",
            i32,
        ),
        ParamDef("COM_DISARM_LAND", 2.0, -1.0, 20.0, "Auto-disarm delay after landing", "s"),
        ParamDef("COM_DISARM_PRFLT", 10.0, -1.0, 20.0, "Auto-disarm delay before takeoff", "s"),
        ParamDef("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "Offboard loss timeout", "s"),
        ParamDef(
            "COM_OBL_RC_ACT",
            0,
            0,
            7,
            "Offboard loss action: 0 Position, 1 Altitude, 2 Manual (Hold without sticks), "
            "3 return, 4 land, 5 hold, 6 terminate, 7 disarm",
            "",
            i32,
        ),
        ParamDef(
            "COM_RCL_EXCEPT",
            0,
            0,
            31,
            "RC loss exceptions (bitmask): 1 Mission, 2 Hold (and Takeoff), 4 Offboard",
            "",
            i32,
        ),
        ParamDef(
            "NAV_RCL_ACT",
            2,
            0,
            6,
            "RC (manual control) loss action: 0 disabled, 1 hold, 2 return, 3 land,"
            " 5 terminate, 6 disarm",
            "",
            i32,
        ),
        ParamDef(
            "COM_RC_LOSS_T",
            0.5,
            0.0,
            35.0,
            "RC loss time: no MANUAL_CONTROL for this long",
            "s",
        ),
        ParamDef("COM_ARM_WO_GPS", 1, 0, 2, "Arming without GPS", "", i32),
        ParamDef("BAT_LOW_THR", 0.15, 0.12, 0.5, "Battery low threshold (arming)", "-"),
        ParamDef("BAT_CRIT_THR", 0.07, 0.05, 0.5, "Battery critical threshold", "-"),
        ParamDef("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "Battery emergency threshold", "-"),
        ParamDef(
            "COM_LOW_BAT_ACT",
            0,
            0,
            3,
            "Low battery action: 0 warn, 1 return, 2 land, 3 return at critical and land "
            "at emergency level",
            "",
            i32,
        ),
        ParamDef("BAT1_N_CELLS", 4, 1, 16, "Battery cell count", "", i32),
        ParamDef("BAT1_CAPACITY", 5000.0, -1.0, 100000.0, "Battery capacity", "mAh"),
        ParamDef(
            "SYS_FAILURE_EN",
            0,
            0,
            1,
            "Enable failure injection (MAV_CMD_INJECT_FAILURE is denied while 0)",
            "",
            i32,
        ),
        ParamDef("SYS_HITL", 0, -1, 2, "Hardware in the loop", "", i32),
        ParamDef("SYS_AUTOSTART", 10016, 0, 9999999, "Airframe (10016: quadrotor)", "", i32),
        ParamDef("MAV_TYPE", 2, 0, 22, "MAVLink vehicle type (2: quadrotor)", "", i32),
        ParamDef("CAL_GYRO0_ID", 1310988, 0, 2**31 - 1, "Gyro 0 device id", "", i32),
        ParamDef("CAL_ACC0_ID", 1310988, 0, 2**31 - 1, "Accelerometer 0 device id", "", i32),
        ParamDef("CAL_MAG0_ID", 197388, 0, 2**31 - 1, "Magnetometer 0 device id", "", i32),
        ParamDef("EKF2_HGT_REF", 1, 0, 3, "Height reference (1: GPS)", "", i32),
        ParamDef(
            "GF_ACTION",
            2,
            0,
            5,
            "Geofence breach action: 0 none, 1 warn, 2 hold, 3 return, 4 terminate, 5 land",
            "",
            i32,
        ),
        ParamDef(
            "GF_MAX_HOR_DIST",
            0.0,
            0.0,
            10000.0,
            "Geofence: largest horizontal distance from home (0: no limit)",
            "m",
        ),
        ParamDef(
            "GF_MAX_VER_DIST",
            0.0,
            0.0,
            10000.0,
            "Geofence: largest height above home (0: no limit)",
            "m",
        ),
        ParamDef("MC_AIRMODE", 0, 0, 2, "Multicopter air mode", "", i32),
        ParamDef("FLW_TGT_HT", 8.0, 8.0, 100.0, "Follow-me height", "m"),
        ParamDef("FLW_TGT_DST", 8.0, 1.0, 100.0, "Follow-me distance", "m"),
        ParamDef("FLW_TGT_FA", 180.0, -180.0, 180.0, "Follow-me angle", "deg"),
        ParamDef("FLW_TGT_RS", 0.1, 0.0, 1.0, "Follow-me responsiveness", "-"),
        ParamDef("FLW_TGT_ALT_M", 0, 0, 2, "Follow-me altitude mode", "", i32),
        ParamDef("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, "Follow-me maximum velocity", "m/s"),
    ]


def _guidance_definitions() -> list[ParamDef]:
    """The vision approach (autopilot.guidance.approach): PPN and the safe distance."""
    return [
        ParamDef("PPN_N", 1.0, 0.0, 10.0, "PPN navigation constant N (Eq 36)", "-"),
        ParamDef("PPN_SAFE_DIST", 2.0, 0.5, 20.0, "Approach: distance held from the target", "m"),
        ParamDef("PPN_SPEED", 3.0, 0.5, 10.0, "Approach: closing speed", "m/s"),
        ParamDef("PPN_ACC_MAX", 4.0, 0.5, 10.0, "Approach: acceleration command limit", "m/s^2"),
        ParamDef("PPN_SEARCH_T", 20.0, 1.0, 300.0, "Approach: yaw scan before giving up", "s"),
        ParamDef("PPN_LOST_T", 1.0, 0.1, 10.0, "Approach: target unseen this long is lost", "s"),
        ParamDef("PPN_SCAN_RATE", 30.0, 5.0, 90.0, "Approach: yaw rate of the scan", "deg/s"),
        ParamDef("PPN_MIN_ALT", 1.0, 0.3, 20.0, "Approach: lowest stop point above home", "m"),
    ]


def _autotune_definitions() -> list[ParamDef]:
    """The in-flight autotune (``autopilot.vehicle.autotune``); MC_AT_* as PX4's."""
    int32 = ParamType.INT32
    return [
        ParamDef("MC_AT_EN", 1, 0, 1, "Autotune: 1 allows MAV_CMD_DO_AUTOTUNE_ENABLE", "", int32),
        ParamDef(
            "MC_AT_APPLY", 2, 0, 2,
            "Autotune result: 0 reported only, 1 applied and saved at disarm, 2 applied and "
            "saved at once", "", int32,
        ),
        ParamDef("PIDA_AT_EVALS", 16, 6, 200, "Autotune: manoeuvres flown per channel", "", int32),
        ParamDef("PIDA_AT_STEP_XY", 0.5, 0.2, 3.0, "Autotune: roll/pitch position step", "m"),
        ParamDef("PIDA_AT_STEP_Z", 0.5, 0.2, 3.0, "Autotune: altitude step", "m"),
        ParamDef("PIDA_AT_STEP_YAW", 30.0, 5.0, 90.0, "Autotune: heading step", "deg"),
        ParamDef(
            "PIDA_AT_ENVELOPE", 1.2, 0.5, 10.0,
            "Autotune: distance from the hover point at which a candidate is reverted", "m",
        ),
        ParamDef(
            "PIDA_AT_SPAN", 3.0, 1.1, 10.0,
            "Autotune: gains searched within the start gains divided and multiplied by this", "-",
        ),
    ]  # fmt: skip


def _logger_definitions() -> list[ParamDef]:
    """PX4's logger (``autopilot.logging``): when it logs, what, and how files are named."""
    i32 = ParamType.INT32
    modes = (
        (-1, "disabled"),
        (0, "when armed until disarm (default)"),
        (1, "from boot until disarm"),
        (2, "from boot until shutdown"),
        (3, "while manual input AUX1 >30%"),
        (4, "from 1st armed until shutdown"),
    )
    profile_bits = (
        (0, "Default set (general log analysis)"),
        (1, "Estimator replay (EKF2)"),
        (2, "Thermal calibration"),
        (3, "System identification"),
        (4, "High rate"),
        (5, "Debug"),
        (6, "Sensor comparison"),
        (7, "Computer Vision and Avoidance"),
        (8, "Raw FIFO high-rate IMU (Gyro)"),
        (9, "Raw FIFO high-rate IMU (Accel)"),
        (10, "Mavlink tunnel message logging"),
    )
    group = "SD Logging"
    return [
        ParamDef(
            "SDLOG_MODE", 0, -1, 4,
            "Logging mode: when a flight log starts and stops (no AUX1 channel arrives "
            "here, so 3 logs nothing)", "", i32, group, modes, reboot_required=True,
        ),
        ParamDef(
            "SDLOG_PROFILE", 1, 0, 2047,
            "Logging topic profile (bitmask); the default set, system identification and "
            "high rate act here, the other sets add nothing", "", i32, group,
            bitmask=profile_bits, reboot_required=True,
        ),
        ParamDef(
            "SDLOG_UTC_OFFSET", 0, -1000, 1000,
            "UTC offset of the log file names and time_ref_utc", "min", i32, group,
        ),
        ParamDef("SDLOG_UUID", 1, 0, 1, "Log UUID: 1 writes sys_uuid into the log", "", i32,
                 group),
    ]  # fmt: skip


def all_definitions() -> list[ParamDef]:
    """The full list, in the order the vehicle reports it: the vehicle's own (PX4 names
    with PX4's group), then the rest of PX4's multicopter set, which has no effect here
    (``autopilot.params.px4_facts``)."""
    own = [
        px4_facts.with_px4_group(d)
        for d in _pida_definitions()
        + _position_definitions()
        + _vehicle_definitions()
        + _guidance_definitions()
        + _autotune_definitions()
        + _logger_definitions()
    ]
    return own + px4_facts.inactive_definitions(d.name for d in own)


def default_registry() -> ParamRegistry:
    """A registry with every parameter at its default."""
    return ParamRegistry(all_definitions())
