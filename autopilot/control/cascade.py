"""The control cascade: position → velocity → attitude → body rate → mixer, each a small class with its own PIDs.

Units: positions m and velocities m/s (NED); the velocity loop commands a kinematic acceleration (m/s²), turned into a
thrust vector with the hover thrust (MPC_THR_HOVER, then estimated in flight); the attitude loop commands body rates
(rad/s); the rate loop commands a normalized torque (PX4's scale, −1..1), which the mixer allocates to the rotors.
The vehicle is known only through its parameters: no mass, inertia or motor model here.
Every loop is reset when the flight mode changes what it controls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from autopilot.control.mixer import Mixer, rotor_geometry
from autopilot.control.pid import Pid
from autopilot.params import Params

G = 9.80665
NAN = float("nan")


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


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _quat_conj(q):
    return (q[0], -q[1], -q[2], -q[3])


def _body_z(q):
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def yaw_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def attitude_from_thrust(thrust_ned: tuple[float, float, float], yaw: float) -> tuple[float, float, float, float]:
    """The attitude whose body −z points along the thrust vector, with the given yaw (PX4 bodyzToAttitude)."""
    n = math.sqrt(sum(c * c for c in thrust_ned))
    if n < 1e-9:
        zb = (0.0, 0.0, 1.0)
    else:
        zb = tuple(-c / n for c in thrust_ned)
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    xb = (yc[1] * zb[2] - yc[2] * zb[1], yc[2] * zb[0] - yc[0] * zb[2], yc[0] * zb[1] - yc[1] * zb[0])
    nx = math.sqrt(sum(c * c for c in xb))
    if nx < 1e-6:  # thrust horizontal along the yaw axis: any x will do
        xb = (0.0, 0.0, 1.0)
        nx = 1.0
    xb = tuple(c / nx for c in xb)
    yb = (zb[1] * xb[2] - zb[2] * xb[1], zb[2] * xb[0] - zb[0] * xb[2], zb[0] * xb[1] - zb[1] * xb[0])
    # rotation matrix columns xb, yb, zb → quaternion
    m00, m11, m22 = xb[0], yb[1], zb[2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (yb[2] - zb[1]) / s, (zb[0] - xb[2]) / s, (xb[1] - yb[0]) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        q = ((yb[2] - zb[1]) / s, 0.25 * s, (yb[0] + xb[1]) / s, (zb[0] + xb[2]) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        q = ((zb[0] - xb[2]) / s, (yb[0] + xb[1]) / s, 0.25 * s, (zb[1] + yb[2]) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        q = ((xb[1] - yb[0]) / s, (zb[0] + xb[2]) / s, (zb[1] + yb[2]) / s, 0.25 * s)
    return q if q[0] >= 0 else tuple(-c for c in q)


class RateController:
    """Body-rate PIDs → normalized torque (PX4 RateControl: K·(P·e + I·∫e − D·ω̇), the integrator limited)."""

    def __init__(self, params: Params):
        self.pids = [Pid(0, 0, 0), Pid(0, 0, 0), Pid(0, 0, 0)]
        self.configure(params)

    def configure(self, p: Params) -> None:
        for pid, axis, lim in zip(self.pids, ("ROLL", "PITCH", "YAW"), ("RR", "PR", "YR")):
            k = p[f"MC_{axis}RATE_K"]
            pid.kp, pid.ki, pid.kd = k * p[f"MC_{axis}RATE_P"], k * p[f"MC_{axis}RATE_I"], k * p[f"MC_{axis}RATE_D"]
            pid.integral_limit = p[f"MC_{lim}_INT_LIM"]
            pid.d_cutoff_hz = p["IMU_DGYRO_CUTOFF"]

    def reset(self) -> None:
        for pid in self.pids:
            pid.reset()

    def update(self, rates_sp, rates, dt: float, saturated: bool) -> list[float]:
        """Normalized torque (FRD); `saturated`: the mixer could not deliver the last one, so the integrators hold."""
        return [pid.update(sp, rate, dt, hold_integral=saturated) for pid, sp, rate in zip(self.pids, rates_sp, rates)]


class AttitudeController:
    """Quaternion attitude control with reduced yaw priority (Brescianini et al., as PX4's AttitudeControl)."""

    def __init__(self, params: Params):
        self.configure(params)

    def configure(self, p: Params) -> None:
        self.gains = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        self.yaw_weight = p["MC_YAW_WEIGHT"]
        self.limits = (p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"])

    def update(self, q, q_sp, yaw_rate_ff: float = 0.0) -> list[float]:
        e_z, e_z_d = _body_z(q), _body_z(q_sp)
        # the tilt-only rotation taking the current thrust axis to the desired one (world frame)
        dot = sum(a * b for a, b in zip(e_z, e_z_d))
        cross = (e_z[1] * e_z_d[2] - e_z[2] * e_z_d[1], e_z[2] * e_z_d[0] - e_z[0] * e_z_d[2],
                 e_z[0] * e_z_d[1] - e_z[1] * e_z_d[0])
        w = 1.0 + dot
        if w < 1e-6:  # opposite axes: take the full attitude setpoint
            q_red = q_sp
        else:
            n = math.sqrt(w * w + sum(c * c for c in cross))
            q_red = _quat_mul((w / n, cross[0] / n, cross[1] / n, cross[2] / n), q)
        # add back a share of the yaw error
        q_mix = _quat_mul(_quat_conj(q_red), q_sp)
        qw = max(-1.0, min(1.0, q_mix[0] if q_mix[0] >= 0 else -q_mix[0]))
        qz = max(-1.0, min(1.0, q_mix[3] if q_mix[0] >= 0 else -q_mix[3]))
        yw = self.yaw_weight
        q_target = _quat_mul(q_red, (math.cos(yw * math.acos(qw)), 0.0, 0.0, math.sin(yw * math.asin(qz))))
        qe = _quat_mul(_quat_conj(q), q_target)
        sign = 1.0 if qe[0] >= 0 else -1.0
        rates = [2.0 * sign * qe[i + 1] * k for i, k in enumerate(self.gains)]
        # yaw-rate feed-forward, expressed in body axes
        if yaw_rate_ff:
            zb = _body_z(_quat_conj(q))  # world z in body axes
            rates = [r + yaw_rate_ff * c for r, c in zip(rates, zb)]
        return [max(-lim, min(lim, r)) for r, lim in zip(rates, self.limits)]


class PositionVelocityController:
    """Position P → velocity PID → acceleration → thrust vector, with the tilt and thrust limits and hover thrust."""

    def __init__(self, params: Params, initial_hover: float):
        self.xy = [Pid(0), Pid(0)]
        self.z = Pid(0)
        self.hover = initial_hover
        self.configure(params)

    def configure(self, p: Params) -> None:
        self.p = p
        for pid in self.xy:
            pid.kp, pid.ki, pid.kd = p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
            pid.integral_limit = p["MPC_VEL_I_LIM"]
            pid.d_cutoff_hz = 5.0
            pid.integrate_within = 1.0  # m/s: the integrator learns steady disturbances, not manoeuvres
        self.z.kp, self.z.ki, self.z.kd = p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"]
        self.z.integral_limit = p["MPC_VEL_I_LIM"]
        self.z.d_cutoff_hz = 5.0

    def reset(self) -> None:
        for pid in (*self.xy, self.z):
            pid.reset()

    def velocity_setpoint(self, est, sp: TrajectorySetpoint) -> tuple[list[float], list[float]]:
        """Velocity setpoint (m/s, NED) and the acceleration feed-forward (m/s²) that goes with it.

        Towards a horizontal position target the speed is s(d) = min(Kp·d, √(2·a·d), limit) along the line to it, so
        the vehicle brakes in time; the feed-forward is ds/dt = s′(d)·ḋ, which keeps the velocity loop from lagging.
        """
        p = self.p
        a_ff = [c if math.isfinite(c) else 0.0 for c in sp.acceleration]
        v = [0.0, 0.0, 0.0]
        limit = min(p["MPC_XY_VEL_MAX"], sp.speed_xy) if sp.speed_xy else p["MPC_XY_VEL_MAX"]
        if math.isfinite(sp.position[0]) and math.isfinite(sp.position[1]):
            dn, de = sp.position[0] - est.position[0], sp.position[1] - est.position[1]
            d = math.hypot(dn, de)
            cross = (0.0, 0.0)
            if sp.line_start is not None:
                ln, le = sp.position[0] - sp.line_start[0], sp.position[1] - sp.line_start[1]
                length = math.hypot(ln, le)
                if length > 1.0 and d > 0.5:
                    un, ue = ln / length, le / length
                    along = dn * un + de * ue  # distance left along the line
                    cross = (-(dn - along * un), -(de - along * ue))  # from the line to the vehicle
                    dn, de, d = along * un, along * ue, abs(along)
            if d > 1e-6:
                kp, acc = p["MPC_XY_P"], p["MPC_ACC_HOR"]
                speeds = ((kp * d, kp), (math.sqrt(2.0 * acc * d), acc / max(math.sqrt(2.0 * acc * d), 1e-6)),
                          (limit, 0.0))
                speed, slope = min(speeds)
                un, ue = dn / d, de / d
                closing = est.velocity[0] * un + est.velocity[1] * ue
                v[0], v[1] = speed * un - kp * cross[0], speed * ue - kp * cross[1]
                a_ff[0] -= slope * closing * un
                a_ff[1] -= slope * closing * ue
            for i in (0, 1):
                if math.isfinite(sp.velocity[i]):
                    v[i] += sp.velocity[i]
        else:  # no horizontal position: follow the velocity; NaN leaves the axis uncontrolled (level, drifting)
            v[0], v[1] = sp.velocity[0], sp.velocity[1]
            speed = math.hypot(v[0], v[1])
            if speed > limit:
                v[0], v[1] = v[0] * limit / speed, v[1] * limit / speed
        if math.isfinite(sp.position[2]):
            v[2] = p["MPC_Z_P"] * (sp.position[2] - est.position[2]) + (sp.velocity[2] if math.isfinite(
                sp.velocity[2]) else 0.0)
        elif math.isfinite(sp.velocity[2]):
            v[2] = sp.velocity[2]
        up = min(p["MPC_Z_VEL_MAX_UP"], sp.speed_up) if sp.speed_up else p["MPC_Z_VEL_MAX_UP"]
        down = min(p["MPC_Z_VEL_MAX_DN"], sp.speed_down) if sp.speed_down else p["MPC_Z_VEL_MAX_DN"]
        v[2] = max(-up, min(down, v[2]))
        return v, a_ff

    def thrust_vector(self, est, v_sp, a_ff, dt: float, status: ControlStatus) -> tuple[float, float, float]:
        """Velocity PIDs → acceleration → thrust vector (NED, as a fraction of full thrust)."""
        p = self.p
        a = []
        for pid, sp, v, ff in zip((*self.xy, self.z), v_sp, est.velocity, a_ff):
            if math.isfinite(sp):
                a.append(pid.update(sp, v, dt, feedforward=ff))
            else:  # an uncontrolled axis: only the feed-forward (none: stay level)
                pid.reset()
                a.append(ff)
        a_max = p["MPC_ACC_HOR_MAX"]
        horizontal = math.hypot(a[0], a[1])
        if horizontal > a_max:
            a[0], a[1] = a[0] * a_max / horizontal, a[1] * a_max / horizontal
        # tilt limit: |a_xy| ≤ (g − a_z)·tan(tilt_max)
        tilt_cap = max(0.0, G - a[2]) * math.tan(p["MPC_TILTMAX_AIR"])
        horizontal = math.hypot(a[0], a[1])
        if horizontal > tilt_cap:
            a[0], a[1] = (a[0] * tilt_cap / horizontal, a[1] * tilt_cap / horizontal) if horizontal > 0 else (0, 0)
        status.acceleration_sp = a
        scale = self.hover / G
        thrust = [a[0] * scale, a[1] * scale, (a[2] - G) * scale]
        # collective limits: keep the vertical part first, shorten the horizontal one
        t_min, t_max = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        vertical = min(-t_min, max(-t_max, thrust[2]))
        thrust[2] = vertical
        room = math.sqrt(max(t_max * t_max - vertical * vertical, 0.0))
        horizontal = math.hypot(thrust[0], thrust[1])
        if horizontal > room:
            thrust[0], thrust[1] = thrust[0] * room / horizontal, thrust[1] * room / horizontal
        return thrust[0], thrust[1], thrust[2]

    def estimate_hover(self, collective: float, est, dt: float) -> None:
        """Refine the hover thrust: a_up = (T/T_hover − 1)·g in steady flight (PX4 mc_hover_thrust_estimator idea)."""
        if not self.p["MPC_USE_HTE"]:
            self.hover = self.p["MPC_THR_HOVER"]
            return
        a_up = -est.acceleration[2]
        tilt_cos = _body_z(est.q)[2]
        if collective <= 0.05 or tilt_cos < 0.7 or abs(a_up) > 3.0:
            return
        instant = collective * tilt_cos * G / (G + a_up)
        self.hover += min(1.0, dt / 2.0) * (instant - self.hover)
        self.hover = max(0.05, min(0.9, self.hover))


class FlightController:
    """The whole cascade for one vehicle."""

    def __init__(self, params: Params, rotor_count: int):
        self.params = params
        self.mixer = Mixer(rotor_geometry(params, rotor_count), params["THR_MDL_FAC"])
        hover = params["MPC_THR_HOVER"]
        self.position = PositionVelocityController(params, hover)
        self.attitude = AttitudeController(params)
        self.rate = RateController(params)
        self.status = ControlStatus(hover_thrust=hover)
        self._yaw_hold: float | None = None
        params.on_change(self._param_changed)

    def _param_changed(self, name: str, value: float) -> None:
        self.position.configure(self.params)
        self.attitude.configure(self.params)
        self.rate.configure(self.params)
        if name == "THR_MDL_FAC":
            self.mixer.thrust_model_factor = value
        elif name.startswith("CA_ROTOR") and name != "CA_ROTOR_COUNT":
            self.mixer.configure(rotor_geometry(self.params, self.mixer.n))

    def reset(self) -> None:
        """Forget integrators and held headings (on arming, mode changes of the controlled level, landing)."""
        self.position.reset()
        self.rate.reset()
        self._yaw_hold = None

    def idle(self) -> list[float]:
        """Armed on the ground: motors at idle, loops held in reset."""
        self.reset()
        idle = self.params["MOT_IDLE"]
        self.status.motors = [idle] * self.mixer.n
        self.status.collective = 0.0
        return self.status.motors

    def update(self, est, sp, dt: float) -> list[float]:
        st = self.status
        if isinstance(sp, TrajectorySetpoint):
            v_sp, a_ff = self.position.velocity_setpoint(est, sp)
            st.position_sp, st.velocity_sp = list(sp.position), v_sp
            thrust = self.position.thrust_vector(est, v_sp, a_ff, dt, st)
            yaw = sp.yaw
            if not math.isfinite(yaw):
                if self._yaw_hold is None:
                    self._yaw_hold = yaw_of(est.q)
                yaw = self._yaw_hold
            else:
                self._yaw_hold = None
            q_sp = attitude_from_thrust(thrust, yaw)
            collective = math.sqrt(sum(c * c for c in thrust))
            yaw_rate_ff = sp.yaw_rate
            rates_sp = self.attitude.update(est.q, q_sp, yaw_rate_ff)
            self.position.estimate_hover(collective, est, dt)
        else:
            st.position_sp = st.velocity_sp = st.acceleration_sp = [NAN] * 3
            q_sp = sp.q
            collective = sp.thrust
            rates_sp = list(sp.body_rates) if sp.body_rates is not None else self.attitude.update(est.q, q_sp,
                                                                                                   sp.yaw_rate)
        torque = self.rate.update(rates_sp, est.rates, dt, self.mixer.saturated)
        fractions = self.mixer.mix(torque, collective)
        motors = self.mixer.commands(fractions, self.params["MOT_IDLE"])
        st.q_sp, st.rates_sp, st.torque, st.collective = list(q_sp), rates_sp, torque, collective
        st.hover_thrust = self.position.hover
        st.rotor_thrust, st.motors = fractions, motors
        return motors

    def pid_terms(self) -> dict[str, tuple[float, float, float]]:
        out = {}
        for name, pid in zip(("rate_roll", "rate_pitch", "rate_yaw"), self.rate.pids):
            out[name] = (pid.p_term, pid.i_term, pid.d_term)
        for name, pid in zip(("vel_n", "vel_e", "vel_d"), (*self.position.xy, self.position.z)):
            out[name] = (pid.p_term, pid.i_term, pid.d_term)
        return out
