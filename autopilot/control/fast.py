"""The control cascade of cascade.py, flattened into one numba-compiled call (≈5 µs per frame against ≈40 µs).

Same equations, same order of floating-point operations as the readable FlightController, so the motor commands are
the same to the last bit (tests/test_control_fast.py holds them together over flights and corner cases). Read
cascade.py, pid.py and mixer.py for the control; this file only trades readability for speed. Two things make "the
same to the last bit" possible: Python's min/max and tuple-min semantics are spelled out (`_min2`, `_max2`,
`_pair_less`), and `_hypot` is CPython's correctly rounded math.hypot (numba's differs in the last bit now and then).

`FastFlightController` is a drop-in for FlightController: it keeps the gains in the reference objects (configure()
and the parameter listener work as before) and its state — integrators, filters, hover thrust, held heading — in one
array. Everything the rest of the autopilot reads (status, pid_terms(), reset(), idle()) behaves as the reference.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopilot.control.cascade import NAN, FlightController, TrajectorySetpoint

G = 9.80665
T27 = 134217729.0  # 2**27 + 1: Veltkamp–Dekker splitting in _hypot
DBL_MIN = 2.2250738585072014e-308

# input vector: the estimate, the setpoint (two layouts by kind) and the frame's filter coefficients
(I_POS, I_VEL, I_ACC_D, I_Q, I_RATES, I_DT, I_KIND) = (0, 3, 6, 7, 11, 14, 15)
(I_SP_POS, I_SP_VEL, I_SP_ACC, I_SP_YAW, I_SP_YAW_RATE, I_SP_SPEED_XY, I_SP_HAS_LINE, I_SP_LINE, I_SP_SPEED_UP,
 I_SP_SPEED_DOWN) = (16, 19, 22, 25, 26, 27, 28, 29, 31, 32)  # TrajectorySetpoint (kind 0)
I_ATT_Q, I_ATT_THRUST, I_ATT_YAW_RATE, I_ATT_HAS_RATES, I_ATT_RATES = 16, 20, 21, 22, 23  # AttitudeSetpoint (kind 1)
I_ALPHA = 33  # derivative low-pass coefficient of each PID for this dt (6)
N_INPUTS = 39

# configuration vector, from the parameters (refreshed when one changes)
PID_KP, PID_KI, PID_KD, PID_ILIM, PID_DCUT, PID_WITHIN, PID_CFG = range(7)
RATE_ROLL, RATE_PITCH, RATE_YAW, VEL_N, VEL_E, VEL_D = range(6)  # PID order, as pid_terms() names them
C_ATT_GAINS = 6 * PID_CFG
C_YAW_WEIGHT, C_RATE_LIMITS = C_ATT_GAINS + 3, C_ATT_GAINS + 4
(C_XY_VEL_MAX, C_XY_P, C_ACC_HOR, C_Z_P, C_Z_VEL_UP, C_Z_VEL_DN, C_ACC_HOR_MAX, C_TAN_TILT, C_THR_MIN, C_THR_MAX,
 C_USE_HTE, C_THR_HOVER, C_F, C_ONE_MINUS_F, C_ONE_MINUS_F_SQ, C_FOUR_F, C_TWO_F, C_IDLE) = range(C_RATE_LIMITS + 3,
                                                                                                  C_RATE_LIMITS + 21)
N_CONFIG = C_IDLE + 1

# state vector
S_INTEGRAL, S_DERIV, S_LAST, S_HAS_LAST, S_P, S_I, S_D, PID_STATE = range(8)
S_HOVER = 6 * PID_STATE
S_YAW_HOLD, S_HAS_YAW_HOLD, S_SATURATED = S_HOVER + 1, S_HOVER + 2, S_HOVER + 3
N_STATE = S_HOVER + 4

# outputs after the motors and the rotor thrusts (n each)
O_V_SP, O_A_SP, O_Q_SP, O_RATES_SP, O_TORQUE, O_COLLECTIVE, N_STATUS = 0, 3, 6, 10, 13, 16, 17


# --- Python's semantics, spelled out --------------------------------------------------------------------------
@numba.njit(cache=True)
def _max2(a, b):
    """max(a, b) as Python computes it: a unless b > a."""
    return b if b > a else a


@numba.njit(cache=True)
def _min2(a, b):
    """min(a, b) as Python computes it: a unless b < a."""
    return b if b < a else a


@numba.njit(cache=True)
def _pair_less(b0, b1, a0, a1):
    """(b0, b1) < (a0, a1) as Python compares tuples."""
    if not b0 == a0:
        return b0 < a0
    if not b1 == a1:
        return b1 < a1
    return False


@numba.njit(cache=True)
def _hypot(a, b):
    """math.hypot(a, b) exactly as CPython 3.11 computes it (mathmodule.c vector_norm)."""
    x0, x1 = abs(a), abs(b)
    mx = 0.0
    if x0 > mx:
        mx = x0
    if x1 > mx:
        mx = x1
    if math.isinf(mx):
        return mx
    if math.isnan(x0) or math.isnan(x1):
        return math.nan
    if mx == 0.0:
        return mx
    _, max_e = math.frexp(mx)
    if max_e < -1023:
        return DBL_MIN * _hypot(x0 / DBL_MIN, x1 / DBL_MIN)
    scale = math.ldexp(1.0, -max_e)
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    for k in range(2):
        x = (x0 if k == 0 else x1) * scale
        t = x * T27
        hi = t - (t - x)
        lo = x - hi
        x = hi * hi
        old = csum
        csum += x
        frac1 += (old - csum) + x
        x = 2.0 * hi * lo
        old = csum
        csum += x
        frac2 += (old - csum) + x
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * T27
    hi = t - (t - h)
    lo = h - hi
    x = -hi * hi
    old = csum
    csum += x
    frac1 += (old - csum) + x
    x = -2.0 * hi * lo
    old = csum
    csum += x
    frac2 += (old - csum) + x
    x = -lo * lo
    old = csum
    csum += x
    frac3 += (old - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale


@numba.njit(cache=True)
def _quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@numba.njit(cache=True)
def _body_z(w, x, y, z):
    return 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)


# --- the pieces of the cascade, each as its reference ---------------------------------------------------------
@numba.njit(cache=True)
def _pid(k, setpoint, measurement, dt, feedforward, hold_integral, alpha, cfg, st):
    """Pid.update (pid.py) of PID k, output limits ±inf as the cascade's PIDs have."""
    c, s = k * PID_CFG, k * PID_STATE
    error = setpoint - measurement
    if st[s + S_HAS_LAST] == 0.0 or dt <= 0:
        rate = 0.0
    else:
        rate = (measurement - st[s + S_LAST]) / dt
    st[s + S_LAST], st[s + S_HAS_LAST] = measurement, 1.0
    if cfg[c + PID_DCUT] != 0.0 and dt > 0:
        st[s + S_DERIV] += alpha * (rate - st[s + S_DERIV])
    else:
        st[s + S_DERIV] = rate
    p_term = cfg[c + PID_KP] * error
    d_term = -cfg[c + PID_KD] * st[s + S_DERIV]
    integral = st[s + S_INTEGRAL]
    unsaturated = feedforward + p_term + integral + d_term
    hi, lo = math.inf, -math.inf
    pushing = (unsaturated >= hi and error > 0) or (unsaturated <= lo and error < 0)
    ki = cfg[c + PID_KI]
    if dt > 0 and ki != 0.0 and not hold_integral and not pushing and abs(error) < cfg[c + PID_WITHIN]:
        limit = cfg[c + PID_ILIM]
        integral = _max2(-limit, _min2(limit, integral + ki * error * dt))
        st[s + S_INTEGRAL] = integral
    st[s + S_P], st[s + S_I], st[s + S_D] = p_term, integral, d_term
    return _max2(lo, _min2(hi, feedforward + p_term + integral + d_term))


@numba.njit(cache=True)
def _pid_reset(k, cfg, st):
    """Pid.reset(): integral to 0 (clamped), filter and history forgotten; the last terms stay for the logs."""
    limit = cfg[k * PID_CFG + PID_ILIM]
    s = k * PID_STATE
    st[s + S_INTEGRAL] = _max2(-limit, _min2(limit, 0.0))
    st[s + S_DERIV] = 0.0
    st[s + S_HAS_LAST] = 0.0


@numba.njit(cache=True)
def _velocity_setpoint(inp, cfg, out):
    """PositionVelocityController.velocity_setpoint → v_sp into out; returns the feed-forward (3)."""
    a0, a1, a2 = inp[I_SP_ACC], inp[I_SP_ACC + 1], inp[I_SP_ACC + 2]
    a0 = a0 if math.isfinite(a0) else 0.0
    a1 = a1 if math.isfinite(a1) else 0.0
    a2 = a2 if math.isfinite(a2) else 0.0
    v0, v1, v2 = 0.0, 0.0, 0.0
    speed_xy = inp[I_SP_SPEED_XY]
    limit = _min2(cfg[C_XY_VEL_MAX], speed_xy) if speed_xy != 0.0 else cfg[C_XY_VEL_MAX]
    px, py, pz = inp[I_SP_POS], inp[I_SP_POS + 1], inp[I_SP_POS + 2]
    svx, svy, svz = inp[I_SP_VEL], inp[I_SP_VEL + 1], inp[I_SP_VEL + 2]
    if math.isfinite(px) and math.isfinite(py):
        dn, de = px - inp[I_POS], py - inp[I_POS + 1]
        d = _hypot(dn, de)
        cross0, cross1 = 0.0, 0.0
        if inp[I_SP_HAS_LINE] != 0.0:
            ln, le = px - inp[I_SP_LINE], py - inp[I_SP_LINE + 1]
            length = _hypot(ln, le)
            if length > 1.0 and d > 0.5:
                un, ue = ln / length, le / length
                along = dn * un + de * ue
                cross0, cross1 = -(dn - along * un), -(de - along * ue)
                dn, de, d = along * un, along * ue, abs(along)
        if d > 1e-6:
            kp, acc = cfg[C_XY_P], cfg[C_ACC_HOR]
            braking = math.sqrt(2.0 * acc * d)
            speed, slope = kp * d, kp  # the smallest (speed, slope) pair, as min() of the tuples picks it
            if _pair_less(braking, acc / _max2(braking, 1e-6), speed, slope):
                speed, slope = braking, acc / _max2(braking, 1e-6)
            if _pair_less(limit, 0.0, speed, slope):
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
    else:
        v0, v1 = svx, svy
        speed = _hypot(v0, v1)
        if speed > limit:
            v0, v1 = v0 * limit / speed, v1 * limit / speed
    if math.isfinite(pz):
        v2 = cfg[C_Z_P] * (pz - inp[I_POS + 2]) + (svz if math.isfinite(svz) else 0.0)
    elif math.isfinite(svz):
        v2 = svz
    speed_up, speed_down = inp[I_SP_SPEED_UP], inp[I_SP_SPEED_DOWN]
    up = _min2(cfg[C_Z_VEL_UP], speed_up) if speed_up != 0.0 else cfg[C_Z_VEL_UP]
    down = _min2(cfg[C_Z_VEL_DN], speed_down) if speed_down != 0.0 else cfg[C_Z_VEL_DN]
    v2 = _max2(-up, _min2(down, v2))
    out[O_V_SP], out[O_V_SP + 1], out[O_V_SP + 2] = v0, v1, v2
    return a0, a1, a2


@numba.njit(cache=True)
def _thrust_vector(inp, cfg, st, ff0, ff1, ff2, out):
    """PositionVelocityController.thrust_vector: velocity PIDs → acceleration (into out) → thrust vector."""
    dt = inp[I_DT]
    acc = np.empty(3)
    ffs = (ff0, ff1, ff2)
    for axis in range(3):
        sp, ff = out[O_V_SP + axis], ffs[axis]
        if math.isfinite(sp):
            acc[axis] = _pid(VEL_N + axis, sp, inp[I_VEL + axis], dt, ff, False, inp[I_ALPHA + VEL_N + axis], cfg,
                             st)
        else:  # an uncontrolled axis: only the feed-forward
            _pid_reset(VEL_N + axis, cfg, st)
            acc[axis] = ff
    a0, a1, a2 = acc[0], acc[1], acc[2]
    a_max = cfg[C_ACC_HOR_MAX]
    horizontal = _hypot(a0, a1)
    if horizontal > a_max:
        a0, a1 = a0 * a_max / horizontal, a1 * a_max / horizontal
    tilt_cap = _max2(0.0, G - a2) * cfg[C_TAN_TILT]
    horizontal = _hypot(a0, a1)
    if horizontal > tilt_cap:
        if horizontal > 0:
            a0, a1 = a0 * tilt_cap / horizontal, a1 * tilt_cap / horizontal
        else:
            a0, a1 = 0.0, 0.0
    out[O_A_SP], out[O_A_SP + 1], out[O_A_SP + 2] = a0, a1, a2
    scale = st[S_HOVER] / G
    t0, t1, t2 = a0 * scale, a1 * scale, (a2 - G) * scale
    t_min, t_max = cfg[C_THR_MIN], cfg[C_THR_MAX]
    t2 = _min2(-t_min, _max2(-t_max, t2))
    room = math.sqrt(_max2(t_max * t_max - t2 * t2, 0.0))
    horizontal = _hypot(t0, t1)
    if horizontal > room:
        t0, t1 = t0 * room / horizontal, t1 * room / horizontal
    return t0, t1, t2


@numba.njit(cache=True)
def _attitude_from_thrust(t0, t1, t2, yaw):
    """cascade.attitude_from_thrust."""
    n = math.sqrt(0.0 + t0 * t0 + t1 * t1 + t2 * t2)
    if n < 1e-9:
        z0, z1, z2 = 0.0, 0.0, 1.0
    else:
        z0, z1, z2 = -t0 / n, -t1 / n, -t2 / n
    c0, c1, c2 = -math.sin(yaw), math.cos(yaw), 0.0
    x0, x1, x2 = c1 * z2 - c2 * z1, c2 * z0 - c0 * z2, c0 * z1 - c1 * z0
    nx = math.sqrt(0.0 + x0 * x0 + x1 * x1 + x2 * x2)
    if nx < 1e-6:
        x0, x1, x2 = 0.0, 0.0, 1.0
        nx = 1.0
    x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    m00, m11, m22 = x0, y1, z2
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (y2 - z1) / s, (z0 - x2) / s, (x1 - y0) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        q = ((y2 - z1) / s, 0.25 * s, (y0 + x1) / s, (z0 + x2) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        q = ((z0 - x2) / s, (y0 + x1) / s, 0.25 * s, (z1 + y2) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        q = ((x1 - y0) / s, (z0 + x2) / s, (z1 + y2) / s, 0.25 * s)
    if q[0] >= 0:
        return q
    return -q[0], -q[1], -q[2], -q[3]


@numba.njit(cache=True)
def _attitude(inp, cfg, sw, sx, sy, sz, yaw_rate_ff, out):
    """AttitudeController.update: rates setpoint into out."""
    w, x, y, z = inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3]
    e0, e1, e2 = _body_z(w, x, y, z)
    d0, d1, d2 = _body_z(sw, sx, sy, sz)
    dot = 0.0 + e0 * d0 + e1 * d1 + e2 * d2
    c0, c1, c2 = e1 * d2 - e2 * d1, e2 * d0 - e0 * d2, e0 * d1 - e1 * d0
    v = 1.0 + dot
    if v < 1e-6:
        rw, rx, ry, rz = sw, sx, sy, sz
    else:
        n = math.sqrt(v * v + (0.0 + c0 * c0 + c1 * c1 + c2 * c2))
        rw, rx, ry, rz = _quat_mul(v / n, c0 / n, c1 / n, c2 / n, w, x, y, z)
    mw, mx, my, mz = _quat_mul(rw, -rx, -ry, -rz, sw, sx, sy, sz)
    qw = _max2(-1.0, _min2(1.0, mw if mw >= 0 else -mw))
    qz = _max2(-1.0, _min2(1.0, mz if mw >= 0 else -mz))
    yw = cfg[C_YAW_WEIGHT]
    tw, tx, ty, tz = _quat_mul(rw, rx, ry, rz, math.cos(yw * math.acos(qw)), 0.0, 0.0, math.sin(yw * math.asin(qz)))
    ew, ex, ey, ez = _quat_mul(w, -x, -y, -z, tw, tx, ty, tz)
    sign = 1.0 if ew >= 0 else -1.0
    r0 = 2.0 * sign * ex * cfg[C_ATT_GAINS]
    r1 = 2.0 * sign * ey * cfg[C_ATT_GAINS + 1]
    r2 = 2.0 * sign * ez * cfg[C_ATT_GAINS + 2]
    if yaw_rate_ff != 0.0:
        b0, b1, b2 = _body_z(w, -x, -y, -z)  # world z in body axes
        r0, r1, r2 = r0 + yaw_rate_ff * b0, r1 + yaw_rate_ff * b1, r2 + yaw_rate_ff * b2
    lim = cfg[C_RATE_LIMITS]
    out[O_RATES_SP] = _max2(-lim, _min2(lim, r0))
    lim = cfg[C_RATE_LIMITS + 1]
    out[O_RATES_SP + 1] = _max2(-lim, _min2(lim, r1))
    lim = cfg[C_RATE_LIMITS + 2]
    out[O_RATES_SP + 2] = _max2(-lim, _min2(lim, r2))


@numba.njit(cache=True)
def _estimate_hover(inp, cfg, st, collective):
    """PositionVelocityController.estimate_hover."""
    if cfg[C_USE_HTE] == 0.0:
        st[S_HOVER] = cfg[C_THR_HOVER]
        return
    a_up = -inp[I_ACC_D]
    tilt_cos = _body_z(inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3])[2]
    if collective <= 0.05 or tilt_cos < 0.7 or abs(a_up) > 3.0:
        return
    instant = collective * tilt_cos * G / (G + a_up)
    hover = st[S_HOVER]
    hover += _min2(1.0, inp[I_DT] / 2.0) * (instant - hover)
    st[S_HOVER] = _max2(0.05, _min2(0.9, hover))


@numba.njit(cache=True)
def _mix(cfg, mix, st, collective, out, n):
    """Mixer.mix → rotor thrust fractions into out[n:2n]; Mixer.commands → motor commands into out[0:n]."""
    tq0, tq1, tq2 = out[2 * n + O_TORQUE], out[2 * n + O_TORQUE + 1], out[2 * n + O_TORQUE + 2]
    rp = np.empty(n)
    u = np.empty(n)
    for i in range(n):
        rp[i] = tq0 * mix[0, i] + tq1 * mix[1, i]
    high, low = rp[0], rp[0]  # max(rp), min(rp) as Python finds them
    for i in range(1, n):
        high = rp[i] if rp[i] > high else high
        low = rp[i] if rp[i] < low else low
    spread = high - low
    saturated = False
    if spread > 1.0:  # roll/pitch alone exceed the actuators: scale them
        for i in range(n):
            rp[i] = rp[i] / spread
        saturated = True
    for i in range(n):
        u[i] = collective * mix[3, i] + rp[i]
    high, low = u[0], u[0]
    for i in range(1, n):
        high = u[i] if u[i] > high else high
        low = u[i] if u[i] < low else low
    if high > 1.0:
        for i in range(n):
            u[i] = u[i] - (high - 1.0)
        saturated = True
    elif low < 0.0:
        for i in range(n):
            u[i] = u[i] - low
        saturated = True
    scale = 1.0
    for i in range(n):
        v, y = u[i], tq2 * mix[2, i]
        if y > 0 and v + y > 1.0:
            scale = _min2(scale, _max2(0.0, (1.0 - v) / y))
        elif y < 0 and v + y < 0.0:
            scale = _min2(scale, _max2(0.0, -v / y))
    if scale < 1.0:
        saturated = True
    st[S_SATURATED] = 1.0 if saturated else 0.0
    f, idle = cfg[C_F], cfg[C_IDLE]
    for i in range(n):
        t = _min2(1.0, _max2(0.0, u[i] + scale * (tq2 * mix[2, i])))
        out[n + i] = t
        if f <= 1e-6:
            m = t
        else:
            m = (-cfg[C_ONE_MINUS_F] + math.sqrt(cfg[C_ONE_MINUS_F_SQ] + cfg[C_FOUR_F] * t)) / cfg[C_TWO_F]
        out[i] = _min2(1.0, _max2(idle, m))


@numba.njit(cache=True)
def cascade_update(inp, cfg, mix, st, out):
    """FlightController.update: the estimate and setpoint in `inp` → motor commands and status into `out`."""
    n = mix.shape[1]
    o = out[2 * n:]
    dt = inp[I_DT]
    if inp[I_KIND] == 0.0:  # TrajectorySetpoint
        ff0, ff1, ff2 = _velocity_setpoint(inp, cfg, o)
        t0, t1, t2 = _thrust_vector(inp, cfg, st, ff0, ff1, ff2, o)
        yaw = inp[I_SP_YAW]
        if not math.isfinite(yaw):
            if st[S_HAS_YAW_HOLD] == 0.0:
                w, x, y, z = inp[I_Q], inp[I_Q + 1], inp[I_Q + 2], inp[I_Q + 3]
                st[S_YAW_HOLD] = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
                st[S_HAS_YAW_HOLD] = 1.0
            yaw = st[S_YAW_HOLD]
        else:
            st[S_HAS_YAW_HOLD] = 0.0
        sw, sx, sy, sz = _attitude_from_thrust(t0, t1, t2, yaw)
        collective = math.sqrt(0.0 + t0 * t0 + t1 * t1 + t2 * t2)
        _attitude(inp, cfg, sw, sx, sy, sz, inp[I_SP_YAW_RATE], o)
        _estimate_hover(inp, cfg, st, collective)
    else:  # AttitudeSetpoint
        sw, sx, sy, sz = inp[I_ATT_Q], inp[I_ATT_Q + 1], inp[I_ATT_Q + 2], inp[I_ATT_Q + 3]
        collective = inp[I_ATT_THRUST]
        if inp[I_ATT_HAS_RATES] != 0.0:
            for i in range(3):
                o[O_RATES_SP + i] = inp[I_ATT_RATES + i]
        else:
            _attitude(inp, cfg, sw, sx, sy, sz, inp[I_ATT_YAW_RATE], o)
    o[O_Q_SP], o[O_Q_SP + 1], o[O_Q_SP + 2], o[O_Q_SP + 3] = sw, sx, sy, sz
    o[O_COLLECTIVE] = collective
    # RateController.update: body-rate PIDs (holding their integrals while the mixer saturates) → normalized torque
    hold = st[S_SATURATED] != 0.0
    for r in range(3):
        o[O_TORQUE + r] = _pid(RATE_ROLL + r, o[O_RATES_SP + r], inp[I_RATES + r], dt, 0.0, hold,
                               inp[I_ALPHA + RATE_ROLL + r], cfg, st)
    _mix(cfg, mix, st, collective, out, n)


class FastFlightController(FlightController):
    """FlightController with update() compiled (see the module doc); same results, same interface."""

    def __init__(self, params, rotor_count: int):
        super().__init__(params, rotor_count)
        n = self.mixer.n
        self._mix = np.zeros((4, n))
        self._inp, self._cfg, self._st = np.zeros(N_INPUTS), np.zeros(N_CONFIG), np.zeros(N_STATE)
        self._out = np.zeros(2 * n + N_STATUS)
        self._st[S_HOVER] = self.position.hover
        self._alpha_for = None  # (dt, cut-offs) the filter coefficients in _inp were computed for
        self._pack_config()
        # compile (or load from numba's cache) now, not at the first frame in flight: that takes ~0.5 s, which in
        # real-time mode would hold the commands back just as the vehicle takes off
        cascade_update(self._inp.copy(), self._cfg, self._mix, self._st.copy(), self._out.copy())

    def _pids(self):
        return (*self.rate.pids, *self.position.xy, self.position.z)

    def _pack_config(self) -> None:
        """The gains and limits the reference objects hold (after configure()), as the kernel's vector."""
        c, p, m = self._cfg, self.params, self.mixer
        for k, pid in enumerate(self._pids()):
            c[k * PID_CFG:(k + 1) * PID_CFG] = (pid.kp, pid.ki, pid.kd, pid.integral_limit, pid.d_cutoff_hz or 0.0,
                                                pid.integrate_within)
        att = self.attitude
        c[C_ATT_GAINS:C_ATT_GAINS + 3], c[C_YAW_WEIGHT] = att.gains, att.yaw_weight
        c[C_RATE_LIMITS:C_RATE_LIMITS + 3] = att.limits
        c[C_XY_VEL_MAX], c[C_XY_P], c[C_ACC_HOR] = p["MPC_XY_VEL_MAX"], p["MPC_XY_P"], p["MPC_ACC_HOR"]
        c[C_Z_P], c[C_Z_VEL_UP], c[C_Z_VEL_DN] = p["MPC_Z_P"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
        c[C_ACC_HOR_MAX], c[C_TAN_TILT] = p["MPC_ACC_HOR_MAX"], math.tan(p["MPC_TILTMAX_AIR"])
        c[C_THR_MIN], c[C_THR_MAX] = p["MPC_THR_MIN"], p["MPC_THR_MAX"]
        c[C_USE_HTE], c[C_THR_HOVER] = (1.0 if p["MPC_USE_HTE"] else 0.0), p["MPC_THR_HOVER"]
        f = m.thrust_model_factor
        c[C_F], c[C_ONE_MINUS_F], c[C_ONE_MINUS_F_SQ], c[C_FOUR_F], c[C_TWO_F] = f, 1 - f, (1 - f) ** 2, 4 * f, 2 * f
        c[C_IDLE] = p["MOT_IDLE"]
        self._mix[:] = (m._roll, m._pitch, m._yaw, m._thrust)
        self._alpha_for = None

    def _param_changed(self, name: str, value: float) -> None:
        super()._param_changed(name, value)
        self._pack_config()

    def _alphas(self, dt: float) -> None:
        """Each PID's derivative low-pass coefficient for this dt, as Pid._filter_alpha computes it."""
        if self._alpha_for != dt:
            self._alpha_for = dt
            for k, pid in enumerate(self._pids()):
                self._inp[I_ALPHA + k] = pid._filter_alpha(dt) if pid.d_cutoff_hz and dt > 0 else 0.0

    def reset(self) -> None:
        st, c = self._st, self._cfg
        for k in range(6):
            limit = c[k * PID_CFG + PID_ILIM]
            st[k * PID_STATE + S_INTEGRAL] = max(-limit, min(limit, 0.0))
            st[k * PID_STATE + S_DERIV] = st[k * PID_STATE + S_HAS_LAST] = 0.0
        st[S_HAS_YAW_HOLD] = 0.0
        self._yaw_hold = None

    def update(self, est, sp, dt: float) -> list[float]:
        x, st = self._inp, self.status
        self._alphas(dt)
        x[0:16] = (*est.position, *est.velocity, est.acceleration[2], *est.q, *est.rates, dt, 0.0)
        trajectory = isinstance(sp, TrajectorySetpoint)
        if trajectory:
            line = sp.line_start
            x[16:33] = (*sp.position, *sp.velocity, *sp.acceleration, sp.yaw, sp.yaw_rate, sp.speed_xy or 0.0,
                        0.0 if line is None else 1.0, *(line or (0.0, 0.0)), sp.speed_up or 0.0,
                        sp.speed_down or 0.0)
        else:
            rates = sp.body_rates
            x[I_KIND] = 1.0
            x[16:26] = (*sp.q, sp.thrust, sp.yaw_rate, 0.0 if rates is None else 1.0, *(rates or (0.0, 0.0, 0.0)))
        cascade_update(x, self._cfg, self._mix, self._st, self._out)
        n = self.mixer.n
        out = self._out.tolist()
        o = 2 * n
        if trajectory:
            st.position_sp, st.velocity_sp = list(sp.position), out[o + O_V_SP:o + O_V_SP + 3]
            st.acceleration_sp = out[o + O_A_SP:o + O_A_SP + 3]
            st.q_sp, st.collective = out[o + O_Q_SP:o + O_Q_SP + 4], out[o + O_COLLECTIVE]
            st.rates_sp = out[o + O_RATES_SP:o + O_RATES_SP + 3]
            self._yaw_hold = self._st[S_YAW_HOLD] if self._st[S_HAS_YAW_HOLD] else None
        else:
            st.position_sp = st.velocity_sp = st.acceleration_sp = [NAN] * 3
            st.q_sp, st.collective = list(sp.q), sp.thrust
            st.rates_sp = list(sp.body_rates) if sp.body_rates is not None else out[o + O_RATES_SP:o + O_RATES_SP + 3]
        st.torque = out[o + O_TORQUE:o + O_TORQUE + 3]
        self.position.hover = st.hover_thrust = float(self._st[S_HOVER])
        self.mixer.saturated = bool(self._st[S_SATURATED])
        st.rotor_thrust, st.motors = out[n:o], out[:n]
        return st.motors

    def pid_terms(self) -> dict[str, tuple[float, float, float]]:
        s = self._st.tolist()
        names = ("rate_roll", "rate_pitch", "rate_yaw", "vel_n", "vel_e", "vel_d")
        return {name: (s[k * PID_STATE + S_P], s[k * PID_STATE + S_I], s[k * PID_STATE + S_D])
                for k, name in enumerate(names)}

