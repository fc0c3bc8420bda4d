"""The control cascade: position → velocity → attitude → body rate → mixer, one implementation.

Each loop is a small stage function on plain arrays (quadsitl.compiled), named after what it computes;
`cascade_update`, the controller's one compiled kernel, composes them for one frame, with the PIDs (pid.py), the mixer
(mixer.py) and the shared core's rotations (quadsitl.rotations), and `FlightController` packs the estimate and
setpoint in and the status out. Under NUMBA_DISABLE_JIT=1 the same source runs as plain Python: that is the readable
reference (no second copy).

Units: positions m and velocities m/s (NED); the velocity loop commands a kinematic acceleration (m/s²), turned into a
thrust vector with the hover thrust (MPC_THR_HOVER, then estimated in flight); the attitude loop commands body rates
(rad/s); the rate loop commands a normalized torque (PX4's scale, −1..1), which the mixer allocates to the rotors.
The vehicle is known only through its parameters: no mass, inertia or motor model here.
Every loop is reset when the flight mode changes what it controls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.control.mixer import mix, motor_command, normalized_allocation, rotor_geometry
from autopilot.control.pid import N_GAINS, N_STATE as PID_STATE, D_TERM, P_TERM, gains_row, pid_reset, pid_update
from autopilot.params import Params
from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.compiled import borrow, kernel, stage
from quadsitl.rotations import heading, quat_product, rotation_matrix

G = STANDARD_GRAVITY
NAN = float("nan")
PID_NAMES = ("rate_roll", "rate_pitch", "rate_yaw", "vel_n", "vel_e", "vel_d")  # rows of the PID arrays
RATE_ROLL, VEL_N = 0, 3

# the input vector: the estimate, the frame's dt, then the setpoint in one of two layouts
(I_POS, I_VEL, I_ACC_D, I_Q, I_RATES, I_DT, I_KIND) = (0, 3, 6, 7, 11, 14, 15)
KIND_TRAJECTORY, KIND_ATTITUDE = 0.0, 1.0
(I_SP_POS, I_SP_VEL, I_SP_ACC, I_SP_YAW, I_SP_YAW_RATE, I_SP_SPEED_XY, I_SP_HAS_LINE, I_SP_LINE, I_SP_SPEED_UP,
 I_SP_SPEED_DOWN) = (16, 19, 22, 25, 26, 27, 28, 29, 31, 32)  # TrajectorySetpoint
I_ATT_Q, I_ATT_THRUST, I_ATT_YAW_RATE, I_ATT_HAS_RATES, I_ATT_RATES = 16, 20, 21, 22, 23  # AttitudeSetpoint
N_INPUTS = 33
# the configuration vector, from the parameters (the PID gains are an array of their own)
(C_ROLL_P, C_PITCH_P, C_YAW_P, C_YAW_WEIGHT, C_ROLLRATE_MAX, C_PITCHRATE_MAX, C_YAWRATE_MAX, C_XY_VEL_MAX, C_XY_P,
 C_ACC_HOR, C_Z_P, C_Z_VEL_UP, C_Z_VEL_DN, C_ACC_HOR_MAX, C_TAN_TILT, C_THR_MIN, C_THR_MAX, C_USE_HTE, C_THR_HOVER,
 C_THR_MDL_FAC, C_IDLE, N_CONFIG) = range(22)
# the state vector besides the PIDs': hover thrust, held heading, whether the mixer saturated last frame
S_HOVER, S_YAW_HOLD, S_HAS_YAW_HOLD, S_SATURATED, N_CASCADE_STATE = range(5)
# the output vector: motor commands (n), rotor thrust fractions (n), then these
O_V_SP, O_A_SP, O_Q_SP, O_RATES_SP, O_TORQUE, O_COLLECTIVE, N_STATUS = 0, 3, 6, 10, 13, 16, 17


@dataclass
class TrajectorySetpoint:
    """What the position modes ask for (PX4's trajectory_setpoint): NaN leaves an axis to the next field."""

    position: tuple[float, float, float] = (NAN, NAN, NAN)
    velocity: tuple[float, float, float] = (NAN, NAN, NAN)  # used where position is NaN; else a feed-forward
    acceleration: tuple[float, float, float] = (NAN, NAN, NAN)  # feed-forward
    yaw: float = NAN  # NaN: keep the heading
    yaw_rate: float = 0.0
    speed_xy: float | None = None  # horizontal speed limit (m/s) for this setpoint
    line_start: tuple[float, float] | None = None  # fly the straight line from here to the position (missions)
    speed_up: float | None = None
    speed_down: float | None = None


@dataclass
class AttitudeSetpoint:
    """What the stick modes and offboard attitude ask for: an attitude and a collective thrust (0..1)."""

    q: tuple[float, float, float, float]
    thrust: float
    yaw_rate: float = 0.0  # feed-forward, rad/s
    body_rates: tuple[float, float, float] | None = None  # if given, attitude is ignored


@dataclass
class ControlStatus:
    """The cascade's intermediate setpoints of the last update, for telemetry and logs."""

    position_sp: list[float] = field(default_factory=lambda: [NAN] * 3)
    velocity_sp: list[float] = field(default_factory=lambda: [NAN] * 3)
    acceleration_sp: list[float] = field(default_factory=lambda: [NAN] * 3)
    q_sp: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    rates_sp: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    torque: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    collective: float = 0.0
    hover_thrust: float = 0.5
    rotor_thrust: list[float] = field(default_factory=list)
    motors: list[float] = field(default_factory=list)
    pid_terms: dict[str, tuple[float, float, float]] = field(default_factory=dict)


# --- quaternions ---------------------------------------------------------------------------------------------
@stage
def body_z(w, x, y, z):
    """The body z axis (down through the floor) in world axes: the third column of R(q)."""
    r = rotation_matrix(w, x, y, z)
    return r[0][2], r[1][2], r[2][2]


def yaw_of(q) -> float:
    """Heading of the attitude q (rad)."""
    return heading(q[0], q[1], q[2], q[3])


@stage
def thrust_to_attitude(t0, t1, t2, yaw):
    """The attitude whose body −z points along the thrust vector (NED), with the given yaw (PX4 bodyzToAttitude)."""
    n = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    if n < 1e-9:
        z0, z1, z2 = 0.0, 0.0, 1.0
    else:
        z0, z1, z2 = -t0 / n, -t1 / n, -t2 / n
    c0, c1, c2 = -math.sin(yaw), math.cos(yaw), 0.0
    x0, x1, x2 = c1 * z2 - c2 * z1, c2 * z0 - c0 * z2, c0 * z1 - c1 * z0
    nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nx < 1e-6:  # thrust horizontal along the yaw axis: any x will do
        x0, x1, x2, nx = 0.0, 0.0, 1.0, 1.0
    x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    # rotation matrix columns x, y, z → quaternion
    tr = x0 + y1 + z2
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (y2 - z1) / s, (z0 - x2) / s, (x1 - y0) / s
    elif x0 > y1 and x0 > z2:
        s = math.sqrt(1.0 + x0 - y1 - z2) * 2
        w, x, y, z = (y2 - z1) / s, 0.25 * s, (y0 + x1) / s, (z0 + x2) / s
    elif y1 > z2:
        s = math.sqrt(1.0 + y1 - x0 - z2) * 2
        w, x, y, z = (z0 - x2) / s, (y0 + x1) / s, 0.25 * s, (z1 + y2) / s
    else:
        s = math.sqrt(1.0 + z2 - x0 - y1) * 2
        w, x, y, z = (x1 - y0) / s, (z0 + x2) / s, (z1 + y2) / s, 0.25 * s
    if w < 0:
        return -w, -x, -y, -z
    return w, x, y, z


def attitude_from_thrust(thrust_ned, yaw: float) -> tuple[float, float, float, float]:
    """thrust_to_attitude for a thrust vector given as a sequence."""
    return thrust_to_attitude(float(thrust_ned[0]), float(thrust_ned[1]), float(thrust_ned[2]), float(yaw))


# --- the loops ------------------------------------------------------------------------------------------------
@stage
def velocity_setpoint(inp, cfg, out):
    """Position P → velocity setpoint (m/s, NED, into out) and the acceleration feed-forward that goes with it.

    Towards a horizontal position target the speed is s(d) = min(Kp·d, √(2·a·d), limit) along the line to it, so
    the vehicle brakes in time; the feed-forward is ds/dt = s′(d)·ḋ, which keeps the velocity loop from lagging.
    Along a mission leg (line_start) the cross-track error is flown back onto the line with the same Kp.
    """
    a0, a1, a2 = inp[I_SP_ACC], inp[I_SP_ACC + 1], inp[I_SP_ACC + 2]
    a0 = a0 if math.isfinite(a0) else 0.0
    a1 = a1 if math.isfinite(a1) else 0.0
    a2 = a2 if math.isfinite(a2) else 0.0
    v0, v1, v2 = 0.0, 0.0, 0.0
    limit = cfg[C_XY_VEL_MAX]
    if inp[I_SP_SPEED_XY] != 0.0:
        limit = min(limit, inp[I_SP_SPEED_XY])
    px, py, pz = inp[I_SP_POS], inp[I_SP_POS + 1], inp[I_SP_POS + 2]
    svx, svy, svz = inp[I_SP_VEL], inp[I_SP_VEL + 1], inp[I_SP_VEL + 2]
    if math.isfinite(px) and math.isfinite(py):
        dn, de = px - inp[I_POS], py - inp[I_POS + 1]
        d = math.hypot(dn, de)
        cross0, cross1 = 0.0, 0.0
        if inp[I_SP_HAS_LINE] != 0.0:
            ln, le = px - inp[I_SP_LINE], py - inp[I_SP_LINE + 1]
            length = math.hypot(ln, le)
            if length > 1.0 and d > 0.5:
                un, ue = ln / length, le / length
                along = dn * un + de * ue  # distance left along the line
                cross0, cross1 = -(dn - along * un), -(de - along * ue)  # from the line to the vehicle
                dn, de, d = along * un, along * ue, abs(along)
        if d > 1e-6:
            kp, acc = cfg[C_XY_P], cfg[C_ACC_HOR]
            speed, slope = kp * d, kp  # the smallest of the three speeds, and its slope ds/dd
            braking = math.sqrt(2.0 * acc * d)
            if braking < speed:
                speed, slope = braking, acc / max(braking, 1e-6)
            if limit < speed:
                speed, slope = limit, 0.0
            un, ue = dn / d, de / d
            closing = inp[I_VEL] * un + inp[I_VEL + 1] * ue
            v0, v1 = speed * un - kp * cross0, speed * ue - kp * cross1
            a0 -= slope * closing * un
            a1 -= slope * closing * ue
        if math.isfinite(svx):
            v0 += svx
        if math.isfinite(svy):
            v1 += svy
    else:  # no horizontal position: follow the velocity; NaN leaves the axis uncontrolled (level, drifting)
        v0, v1 = svx, svy
        speed = math.hypot(v0, v1)
        if speed > limit:
            v0, v1 = v0 * limit / speed, v1 * limit / speed
    if math.isfinite(pz):
        v2 = cfg[C_Z_P] * (pz - inp[I_POS + 2]) + (svz if math.isfinite(svz) else 0.0)
    elif math.isfinite(svz):
        v2 = svz
    up, down = cfg[C_Z_VEL_UP], cfg[C_Z_VEL_DN]
    if inp[I_SP_SPEED_UP] != 0.0:
        up = min(up, inp[I_SP_SPEED_UP])
    if inp[I_SP_SPEED_DOWN] != 0.0:
        down = min(down, inp[I_SP_SPEED_DOWN])
    out[O_V_SP], out[O_V_SP + 1], out[O_V_SP + 2] = v0, v1, max(-up, min(down, v2))
    return a0, a1, a2


@stage
def thrust_vector(inp, cfg, gains, pids, st, ff0, ff1, ff2, out):
    """Velocity PIDs → acceleration (m/s², into out) → thrust vector (NED, fraction of full thrust), with the
    horizontal acceleration, tilt and collective limits."""
    dt = inp[I_DT]
    acc = np.empty(3)
    ffs = (ff0, ff1, ff2)
    for axis in range(3):
        sp, ff = out[O_V_SP + axis], ffs[axis]
        if math.isfinite(sp):
            acc[axis] = pid_update(gains, pids, VEL_N + axis, sp, inp[I_VEL + axis], dt, ff, False, math.nan)
        else:  # an uncontrolled axis: only the feed-forward (none: stay level)
            pid_reset(gains, pids, VEL_N + axis, 0.0)
            acc[axis] = ff
    a0, a1, a2 = acc[0], acc[1], acc[2]
    a_max = cfg[C_ACC_HOR_MAX]
    horizontal = math.hypot(a0, a1)
    if horizontal > a_max:
        a0, a1 = a0 * a_max / horizontal, a1 * a_max / horizontal
    tilt_cap = max(0.0, G - a2) * cfg[C_TAN_TILT]  # tilt limit: |a_xy| ≤ (g − a_z)·tan(tilt_max)
    horizontal = math.hypot(a0, a1)
    if horizontal > tilt_cap:
        a0, a1 = (a0 * tilt_cap / horizontal, a1 * tilt_cap / horizontal) if horizontal > 0 else (0.0, 0.0)
    out[O_A_SP], out[O_A_SP + 1], out[O_A_SP + 2] = a0, a1, a2
    scale = st[S_HOVER] / G
    t0, t1, t2 = a0 * scale, a1 * scale, (a2 - G) * scale
    t_min, t_max = cfg[C_THR_MIN], cfg[C_THR_MAX]  # collective limits: the vertical part first, then the horizontal
    t2 = min(-t_min, max(-t_max, t2))
    room = math.sqrt(max(t_max * t_max - t2 * t2, 0.0))
    horizontal = math.hypot(t0, t1)
    if horizontal > room:
        t0, t1 = t0 * room / horizontal, t1 * room / horizontal
    return t0, t1, t2


@stage
def attitude_rates(inp, cfg, sw, sx, sy, sz, yaw_rate_ff, out):
    """Quaternion attitude control with reduced yaw priority (Brescianini et al., as PX4's AttitudeControl):
    body-rate setpoint (rad/s, into out) for the attitude setpoint (sw, sx, sy, sz)."""
    w, x, y, z = inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3]
    e0, e1, e2 = body_z(w, x, y, z)
    d0, d1, d2 = body_z(sw, sx, sy, sz)
    # the tilt-only rotation taking the current thrust axis to the desired one (world frame)
    c0, c1, c2 = e1 * d2 - e2 * d1, e2 * d0 - e0 * d2, e0 * d1 - e1 * d0
    v = 1.0 + e0 * d0 + e1 * d1 + e2 * d2
    if v < 1e-6:  # opposite axes: take the full attitude setpoint
        rw, rx, ry, rz = sw, sx, sy, sz
    else:
        n = math.sqrt(v * v + c0 * c0 + c1 * c1 + c2 * c2)
        rw, rx, ry, rz = quat_product(v / n, c0 / n, c1 / n, c2 / n, w, x, y, z)
    # add back a share of the yaw error
    mw, mx, my, mz = quat_product(rw, -rx, -ry, -rz, sw, sx, sy, sz)
    qw = max(-1.0, min(1.0, abs(mw)))
    qz = max(-1.0, min(1.0, mz if mw >= 0 else -mz))
    yw = cfg[C_YAW_WEIGHT]
    tw, tx, ty, tz = quat_product(rw, rx, ry, rz, math.cos(yw * math.acos(qw)), 0.0, 0.0, math.sin(yw * math.asin(qz)))
    ew, ex, ey, ez = quat_product(w, -x, -y, -z, tw, tx, ty, tz)
    sign = 1.0 if ew >= 0 else -1.0
    r0, r1, r2 = 2.0 * sign * ex * cfg[C_ROLL_P], 2.0 * sign * ey * cfg[C_PITCH_P], 2.0 * sign * ez * cfg[C_YAW_P]
    if yaw_rate_ff != 0.0:  # the yaw-rate feed-forward, in body axes
        b0, b1, b2 = body_z(w, -x, -y, -z)  # world z in body axes
        r0, r1, r2 = r0 + yaw_rate_ff * b0, r1 + yaw_rate_ff * b1, r2 + yaw_rate_ff * b2
    out[O_RATES_SP] = max(-cfg[C_ROLLRATE_MAX], min(cfg[C_ROLLRATE_MAX], r0))
    out[O_RATES_SP + 1] = max(-cfg[C_PITCHRATE_MAX], min(cfg[C_PITCHRATE_MAX], r1))
    out[O_RATES_SP + 2] = max(-cfg[C_YAWRATE_MAX], min(cfg[C_YAWRATE_MAX], r2))


@stage
def estimate_hover(inp, cfg, st, collective):
    """Refine the hover thrust: a_up = (T/T_hover − 1)·g in steady flight (PX4 mc_hover_thrust_estimator idea)."""
    if cfg[C_USE_HTE] == 0.0:
        st[S_HOVER] = cfg[C_THR_HOVER]
        return
    a_up = -inp[I_ACC_D]
    tilt_cos = body_z(inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3])[2]
    if collective <= 0.05 or tilt_cos < 0.7 or abs(a_up) > 3.0:
        return
    instant = collective * tilt_cos * G / (G + a_up)
    hover = st[S_HOVER] + min(1.0, inp[I_DT] / 2.0) * (instant - st[S_HOVER])
    st[S_HOVER] = max(0.05, min(0.9, hover))


@stage
def rate_torques(inp, gains, pids, st, out):
    """Body-rate PIDs → normalized torque (PX4 RateControl: K·(P·e + I·∫e − D·ω̇)); the integrators hold while the
    mixer could not deliver the last frame's torque."""
    hold = st[S_SATURATED] != 0.0
    for axis in range(3):
        out[O_TORQUE + axis] = pid_update(gains, pids, RATE_ROLL + axis, out[O_RATES_SP + axis], inp[I_RATES + axis],
                                          inp[I_DT], 0.0, hold, math.nan)


# the last compiled function: its cache follows the files of the stages it calls (quadsitl.compiled)
@kernel()
def cascade_update(inp, cfg, gains, pids, allocation, st, out):
    """One frame: the estimate and setpoint in `inp` → motor commands, rotor thrusts and the status into `out`.
    The arrays are borrowed (quadsitl.compiled)."""
    inp, cfg, gains, pids = borrow(inp), borrow(cfg), borrow(gains), borrow(pids)
    allocation, st, out = borrow(allocation), borrow(st), borrow(out)
    n = allocation.shape[1]
    o = out[2 * n:]
    if inp[I_KIND] == KIND_TRAJECTORY:
        ff0, ff1, ff2 = velocity_setpoint(inp, cfg, o)
        t0, t1, t2 = thrust_vector(inp, cfg, gains, pids, st, ff0, ff1, ff2, o)
        yaw = inp[I_SP_YAW]
        if not math.isfinite(yaw):  # keep the heading
            if st[S_HAS_YAW_HOLD] == 0.0:
                st[S_YAW_HOLD] = heading(inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3])
                st[S_HAS_YAW_HOLD] = 1.0
            yaw = st[S_YAW_HOLD]
        else:
            st[S_HAS_YAW_HOLD] = 0.0
        sw, sx, sy, sz = thrust_to_attitude(t0, t1, t2, yaw)
        collective = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        attitude_rates(inp, cfg, sw, sx, sy, sz, inp[I_SP_YAW_RATE], o)
        estimate_hover(inp, cfg, st, collective)
    else:
        sw, sx, sy, sz = inp[I_ATT_Q], inp[I_ATT_Q + 1], inp[I_ATT_Q + 2], inp[I_ATT_Q + 3]
        collective = inp[I_ATT_THRUST]
        if inp[I_ATT_HAS_RATES] != 0.0:
            for i in range(3):
                o[O_RATES_SP + i] = inp[I_ATT_RATES + i]
        else:
            attitude_rates(inp, cfg, sw, sx, sy, sz, inp[I_ATT_YAW_RATE], o)
    o[O_Q_SP], o[O_Q_SP + 1], o[O_Q_SP + 2], o[O_Q_SP + 3] = sw, sx, sy, sz
    o[O_COLLECTIVE] = collective
    rate_torques(inp, gains, pids, st, o)
    fractions = out[n:2 * n]
    saturated = mix(allocation, o[O_TORQUE], o[O_TORQUE + 1], o[O_TORQUE + 2], collective, fractions)
    st[S_SATURATED] = 1.0 if saturated else 0.0
    for i in range(n):
        out[i] = motor_command(fractions[i], cfg[C_THR_MDL_FAC], cfg[C_IDLE])


class FlightController:
    """The whole cascade for one vehicle: parameters in, the frame's arrays packed, the status unpacked."""

    def __init__(self, params: Params, rotor_count: int):
        self.params, self.n = params, rotor_count
        self.gains, self.pids = np.zeros((len(PID_NAMES), N_GAINS)), np.zeros((len(PID_NAMES), PID_STATE))
        self.cfg, self.st = np.zeros(N_CONFIG), np.zeros(N_CASCADE_STATE)
        self.allocation = np.zeros((4, rotor_count))
        self._inp, self._out = np.zeros(N_INPUTS), np.zeros(2 * rotor_count + N_STATUS)
        self.configure()
        self.st[S_HOVER] = params["MPC_THR_HOVER"]
        self.status = ControlStatus(hover_thrust=params["MPC_THR_HOVER"])
        params.on_change(self._param_changed)
        # compile (or load from numba's cache) now, not at the first frame in flight: that takes a while, which in
        # real-time mode would hold the commands back just as the vehicle takes off
        cascade_update(self._inp.copy(), self.cfg, self.gains, self.pids.copy(), self.allocation, self.st.copy(),
                       self._out.copy())

    def configure(self) -> None:
        """The gains, limits and allocation from the parameters (at start and whenever one changes)."""
        p = self.params
        for k, axis in enumerate(("ROLL", "PITCH", "YAW")):
            gain = p[f"MC_{axis}RATE_K"]
            self.gains[RATE_ROLL + k] = gains_row(gain * p[f"MC_{axis}RATE_P"], gain * p[f"MC_{axis}RATE_I"],
                                                  gain * p[f"MC_{axis}RATE_D"],
                                                  integral_limit=p[f"MC_{axis[0]}R_INT_LIM"],
                                                  d_cutoff_hz=p["IMU_DGYRO_CUTOFF"])
        for k in range(2):  # the integrator learns steady disturbances (within 1 m/s), not manoeuvres
            self.gains[VEL_N + k] = gains_row(p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"],
                                              integral_limit=p["MPC_VEL_I_LIM"], d_cutoff_hz=5.0,
                                              integrate_within=1.0)
        self.gains[VEL_N + 2] = gains_row(p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"],
                                          integral_limit=p["MPC_VEL_I_LIM"], d_cutoff_hz=5.0)
        self.cfg[:] = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"], p["MC_YAW_WEIGHT"], p["MC_ROLLRATE_MAX"],
                       p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"], p["MPC_XY_VEL_MAX"], p["MPC_XY_P"],
                       p["MPC_ACC_HOR"], p["MPC_Z_P"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"],
                       p["MPC_ACC_HOR_MAX"], math.tan(p["MPC_TILTMAX_AIR"]), p["MPC_THR_MIN"], p["MPC_THR_MAX"],
                       1.0 if p["MPC_USE_HTE"] else 0.0, p["MPC_THR_HOVER"], p["THR_MDL_FAC"], p["MOT_IDLE"])
        self.allocation[:] = normalized_allocation(rotor_geometry(p, self.n)).T

    def _param_changed(self, name: str, value: float) -> None:
        self.configure()

    @property
    def saturated(self) -> bool:
        """Whether the mixer could not deliver the last frame's demand."""
        return bool(self.st[S_SATURATED])

    def reset(self) -> None:
        """Forget integrators and held headings (on arming, mode changes of the controlled level, landing)."""
        for k in range(len(PID_NAMES)):
            pid_reset(self.gains, self.pids, k, 0.0)
        self.st[S_HAS_YAW_HOLD] = 0.0

    def idle(self) -> list[float]:
        """Armed on the ground: motors at idle, loops held in reset."""
        self.reset()
        self.status.motors = [self.params["MOT_IDLE"]] * self.n
        self.status.collective = 0.0
        return self.status.motors

    def update(self, est, sp, dt: float) -> list[float]:
        x, st = self._inp, self.status
        x[0:16] = (*est.position, *est.velocity, est.acceleration[2], *est.q, *est.rates, dt, KIND_TRAJECTORY)
        trajectory = isinstance(sp, TrajectorySetpoint)
        if trajectory:
            line = sp.line_start
            x[16:33] = (*sp.position, *sp.velocity, *sp.acceleration, sp.yaw, sp.yaw_rate, sp.speed_xy or 0.0,
                        0.0 if line is None else 1.0, *(line or (0.0, 0.0)), sp.speed_up or 0.0,
                        sp.speed_down or 0.0)
        else:
            rates = sp.body_rates
            x[I_KIND] = KIND_ATTITUDE
            x[16:26] = (*sp.q, sp.thrust, sp.yaw_rate, 0.0 if rates is None else 1.0, *(rates or (0.0, 0.0, 0.0)))
        cascade_update(x, self.cfg, self.gains, self.pids, self.allocation, self.st, self._out)
        n = self.n
        out = self._out.tolist()
        o = 2 * n
        if trajectory:
            st.position_sp, st.velocity_sp = list(sp.position), out[o + O_V_SP:o + O_V_SP + 3]
            st.acceleration_sp = out[o + O_A_SP:o + O_A_SP + 3]
        else:
            st.position_sp = st.velocity_sp = st.acceleration_sp = [NAN] * 3
        st.q_sp, st.collective = out[o + O_Q_SP:o + O_Q_SP + 4], out[o + O_COLLECTIVE]
        st.rates_sp = out[o + O_RATES_SP:o + O_RATES_SP + 3]
        st.torque = out[o + O_TORQUE:o + O_TORQUE + 3]
        st.hover_thrust = float(self.st[S_HOVER])
        st.rotor_thrust, st.motors = out[n:o], out[:n]
        return st.motors

    def pid_terms(self) -> dict[str, tuple[float, float, float]]:
        """The last (P, I, D) terms of every PID, by name (for the log)."""
        rows = self.pids[:, P_TERM:D_TERM + 1].tolist()
        return {name: tuple(row) for name, row in zip(PID_NAMES, rows)}
