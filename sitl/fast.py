"""The physics step of vehicle.py, flattened into one numba-compiled loop (≈0.3 µs per 1 kHz step).

Same equations, same order of operations as ReferenceStepper; tests/test_fast_agrees.py keeps them together. Read
vehicle.py and the component files for the physics; this file only trades readability for speed.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from quadsitl.compiled import borrow
from sitl.battery import FLAT_MARGIN
from sitl.sensors.fast import sense, unpack_buffer  # inlined: see advance_and_sense
from sitl.environment import FRICTION_SLIP_SPEED_M_S, LIFTOFF_CLEARANCE_M, MAX_PENETRATION_M
from sitl.state import CONTACT_SIZE, OUTPUT_ROTOR0, ROTOR0

# error_model="numpy": a division by zero gives inf or nan instead of raising, so that no division carries a test and
# a branch to raise. Every division here has a non-zero divisor by construction (the airframe loader rejects
# non-physical values) or by an explicit guard.

# indices into the scalar parameter vector
(MASS, GRAV, B, D, J, TAU, R, KE, KQ, CV, CELLS, CAP_AS, RB, SOC0, IAV, ELECTRIC, GROUND_ON, GROUND_DOWN, KG, CG, MU,
 CONTACT_REACH, N_PARAMS) = range(23)


@numba.njit(cache=True, error_model="numpy")
def _interp(x, xp, fp):
    """np.interp for increasing xp (a hand loop: numba's np.interp costs more than the rest of the derivative)."""
    last = xp.shape[0] - 1
    if x >= xp[last]:
        return fp[last]
    if x <= xp[0]:
        return fp[0]
    j = 1
    while xp[j] < x:
        j += 1
    return fp[j - 1] + (x - xp[j - 1]) * (fp[j] - fp[j - 1]) / (xp[j] - xp[j - 1])


@numba.njit(cache=True, error_model="numpy", inline="always")
def _derivative(x, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, xdot, y,
                outputs):
    """xdot at x; the outputs into y too if `outputs` (the RK4 stages leave y alone: only the final state's are
    kept, and every store is one the compiler must order the loads around)."""
    n = reff.shape[0]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    # direction cosine matrix body → NED
    r00 = 1 - 2 * (qy * qy + qz * qz); r01 = 2 * (qx * qy - qw * qz); r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz); r11 = 1 - 2 * (qx * qx + qz * qz); r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy); r21 = 2 * (qy * qz + qw * qx); r22 = 1 - 2 * (qx * qx + qy * qy)
    wx, wy, wz = x[10], x[11], x[12]

    # battery open-circuit voltage
    soc = p[SOC0] - x[13 + n] / p[CAP_AS]
    if soc >= 0.0:
        v_oc = p[CELLS] * _interp(soc, socp, ocvp)
    else:
        v_oc = p[CELLS] * ocvp[0] * max(0.0, 1.0 + soc / FLAT_MARGIN)
    i_av = p[IAV]

    # ESC → motors on the shared bus
    b, d, jr = p[B], p[D], p[J]
    inv_jr = 1.0 / jr if jr > 0.0 else 0.0
    inv_r = 1.0 / p[R] if p[R] > 0.0 else 0.0
    if p[ELECTRIC] > 0.5:
        du = 0.0
        dw = 0.0
        for k in range(n):
            du += u[k] * u[k]
            dw += u[k] * x[13 + k]
        g = p[RB] / p[R]
        v_bus = (v_oc - p[RB] * i_av + g * p[KE] * dw) / (1.0 + g * du)
        if v_bus < 0.0:
            v_bus = 0.0
        i_batt = i_av
        for k in range(n):
            om = x[13 + k]
            cur = (u[k] * v_bus - p[KE] * om) * inv_r
            xdot[13 + k] = (p[KQ] * cur - d * reff[k] * om * om - p[CV] * om) * inv_jr
            if outputs:
                y[9 + k] = u[k] * v_bus
                y[9 + n + k] = cur
                y[9 + 3 * n + k] = p[KQ] * cur
            i_batt += u[k] * cur
    else:
        v_bus = v_oc - p[RB] * i_av
        if v_bus < 0.0:
            v_bus = 0.0
        i_batt = i_av
        for k in range(n):
            om = x[13 + k]
            xdot[13 + k] = (u[k] - om) / p[TAU] if p[TAU] > 0.0 else 0.0
            if outputs:
                y[9 + k] = 0.0
                y[9 + n + k] = 0.0
                y[9 + 3 * n + k] = d * reff[k] * om * om

    # rotors: thrust along −z at each position, drag torque against the spin, angular momentum
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    hx = 0.0
    hy = 0.0
    hz = 0.0
    hdx = 0.0
    hdy = 0.0
    hdz = 0.0
    for k in range(n):
        om = x[13 + k]
        t = b * reff[k] * om * om
        q = d * reff[k] * om * om
        if outputs:
            y[9 + 2 * n + k] = t
        fz -= t
        # r × (0, 0, −t)
        mx += rpos[3 * k + 1] * (-t)
        my -= rpos[3 * k] * (-t)
        mx -= q * raxis[3 * k]
        my -= q * raxis[3 * k + 1]
        mz -= q * raxis[3 * k + 2]
        hx += jr * om * raxis[3 * k]
        hy += jr * om * raxis[3 * k + 1]
        hz += jr * om * raxis[3 * k + 2]
        hdx += jr * xdot[13 + k] * raxis[3 * k]
        hdy += jr * xdot[13 + k] * raxis[3 * k + 1]
        hdz += jr * xdot[13 + k] * raxis[3 * k + 2]

    # drag against the air-relative velocity, in body axes
    ax_ = x[3] - wind[0]
    ay_ = x[4] - wind[1]
    az_ = x[5] - wind[2]
    vbx = r00 * ax_ + r10 * ay_ + r20 * az_
    vby = r01 * ax_ + r11 * ay_ + r21 * az_
    vbz = r02 * ax_ + r12 * ay_ + r22 * az_
    fbx = -drag[0] * vbx * abs(vbx)
    fby = -drag[1] * vby * abs(vby)
    fbz = fz - drag[2] * vbz * abs(vbz)

    # ground contact
    gfx = 0.0
    gfy = 0.0
    gfz = 0.0
    if p[GROUND_ON] > 0.5 and x[2] + p[CONTACT_REACH] > p[GROUND_DOWN]:  # skip when no point can reach the ground
        for c in range(0, contacts.shape[0], 3):
            cx, cy, cz = contacts[c], contacts[c + 1], contacts[c + 2]
            pen = x[2] + r20 * cx + r21 * cy + r22 * cz - p[GROUND_DOWN]
            if pen <= 0.0:
                continue
            # point velocity v + R (ω × c)
            ox = wy * cz - wz * cy
            oy = wz * cx - wx * cz
            oz = wx * cy - wy * cx
            pvx = x[3] + r00 * ox + r01 * oy + r02 * oz
            pvy = x[4] + r10 * ox + r11 * oy + r12 * oz
            pvz = x[5] + r20 * ox + r21 * oy + r22 * oz
            normal = p[KG] * pen + p[CG] * pvz
            if normal <= 0.0:
                continue
            scale = -p[MU] * normal / math.sqrt(pvx * pvx + pvy * pvy + FRICTION_SLIP_SPEED_M_S * FRICTION_SLIP_SPEED_M_S)
            fx = scale * pvx
            fy = scale * pvy
            fzc = -normal
            gfx += fx
            gfy += fy
            gfz += fzc
            # moment c × (Rᵀ f)
            bx = r00 * fx + r10 * fy + r20 * fzc
            by = r01 * fx + r11 * fy + r21 * fzc
            bz = r02 * fx + r12 * fy + r22 * fzc
            mx += cy * bz - cz * by
            my += cz * bx - cx * bz
            mz += cx * by - cy * bx

    inv_m = 1.0 / p[MASS]
    g = p[GRAV]
    accx = (r00 * fbx + r01 * fby + r02 * fbz + gfx) * inv_m
    accy = (r10 * fbx + r11 * fby + r12 * fbz + gfy) * inv_m
    accz = (r20 * fbx + r21 * fby + r22 * fbz + gfz) * inv_m + g

    # rotation: I ω̇ = M − ḣ_r − ω × (I ω + h_r)
    lx = inertia[0][0] * wx + inertia[0][1] * wy + inertia[0][2] * wz + hx
    ly = inertia[1][0] * wx + inertia[1][1] * wy + inertia[1][2] * wz + hy
    lz = inertia[2][0] * wx + inertia[2][1] * wy + inertia[2][2] * wz + hz
    ex = mx - hdx - (wy * lz - wz * ly)
    ey = my - hdy - (wz * lx - wx * lz)
    ez = mz - hdz - (wx * ly - wy * lx)

    xdot[0] = x[3]
    xdot[1] = x[4]
    xdot[2] = x[5]
    xdot[3] = accx
    xdot[4] = accy
    xdot[5] = accz
    xdot[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    xdot[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    xdot[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    xdot[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    xdot[10] = inertia_inv[0][0] * ex + inertia_inv[0][1] * ey + inertia_inv[0][2] * ez
    xdot[11] = inertia_inv[1][0] * ex + inertia_inv[1][1] * ey + inertia_inv[1][2] * ez
    xdot[12] = inertia_inv[2][0] * ex + inertia_inv[2][1] * ey + inertia_inv[2][2] * ez
    xdot[13 + n] = i_batt

    # outputs: specific force in body axes, NED acceleration, electrics
    sx = accx
    sy = accy
    sz = accz - g
    if outputs:
        y[0] = r00 * sx + r10 * sy + r20 * sz
        y[1] = r01 * sx + r11 * sy + r21 * sz
        y[2] = r02 * sx + r12 * sy + r22 * sz
        y[3] = accx
        y[4] = accy
        y[5] = accz
        y[6] = v_bus
        y[7] = i_batt
        y[8] = soc


@numba.njit(cache=True, error_model="numpy", inline="always")
def _constrain(x, p, contacts, n, contact, t, sink_rate):
    norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= norm
    for k in range(n):
        if x[13 + k] < 0.0:
            x[13 + k] = 0.0
    if p[GROUND_ON] < 0.5:
        return
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    deepest = -1e300
    for c in range(0, contacts.shape[0], 3):
        z = contacts[c] * r20 + contacts[c + 1] * r21 + contacts[c + 2] * r22
        if z > deepest:
            deepest = z
    depth = deepest + x[2] - p[GROUND_DOWN]
    if depth > MAX_PENETRATION_M:
        x[2] -= depth - MAX_PENETRATION_M
        if x[5] > 0.0:
            x[5] = 0.0
    if contact[0] == 0.0 and depth > 0.0:  # touchdown
        contact[0] = 1.0
        contact[1] = sink_rate
        contact[2] += 1.0
        if sink_rate > contact[3]:
            contact[3] = sink_rate
        contact[4] = t
    elif contact[0] == 1.0 and depth < -LIFTOFF_CLEARANCE_M:  # lift-off
        contact[0] = 0.0


@numba.njit(cache=True, error_model="numpy")
def advance(x, u, wind, n_steps, dt, t0, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp,
            contact, work, y):
    """Advance x in place by n_steps RK4 steps with u and wind held; write the final state's outputs to y. The
    matrices come flat, row after row (see unpack_constants)."""
    size = x.shape[0]
    n = reff.shape[0]
    k1, k2, k3 = work[0:size], work[size:2 * size], work[2 * size:3 * size]
    k4, xt = work[3 * size:4 * size], work[4 * size:5 * size]
    # The constants as values (tuples) for the loop: every array here is a view of the stepper's one buffer, so the
    # compiler must assume any store may change them and re-read them after each; a value it reads once. (16 % of
    # the step, measured.)
    p = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12], p[13], p[14], p[15],
         p[16], p[17], p[18], p[19], p[20], p[21])
    inertia = ((inertia[0], inertia[1], inertia[2]), (inertia[3], inertia[4], inertia[5]),
               (inertia[6], inertia[7], inertia[8]))
    inertia_inv = ((inertia_inv[0], inertia_inv[1], inertia_inv[2]), (inertia_inv[3], inertia_inv[4], inertia_inv[5]),
                   (inertia_inv[6], inertia_inv[7], inertia_inv[8]))
    drag = (drag[0], drag[1], drag[2])
    instant = p[ELECTRIC] < 0.5 and p[TAU] == 0.0
    for step in range(n_steps):
        if instant:
            for k in range(n):
                x[13 + k] = u[k]
        sink_rate = x[5]
        _derivative(x, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, k1, y, False)
        for i in range(size):
            xt[i] = x[i] + 0.5 * dt * k1[i]
        _derivative(xt, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, k2, y, False)
        for i in range(size):
            xt[i] = x[i] + 0.5 * dt * k2[i]
        _derivative(xt, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, k3, y, False)
        for i in range(size):
            xt[i] = x[i] + dt * k3[i]
        _derivative(xt, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, k4, y, False)
        for i in range(size):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        _constrain(x, p, contacts, n, contact, t0 + (step + 1) * dt, sink_rate)
    _derivative(x, u, wind, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp, k1, y, True)


# The stepper's one array: its constants (pack_constants), then what changes (x, u, contact, y, RK4 work). One array
# because each array argument costs ~0.1 µs to pass from Python, and a 250 Hz frame calls the kernel once for four
# steps of ~0.3 µs.

@numba.njit(cache=True, error_model="numpy")
def unpack_constants(buf):
    """The constants pack_constants put at the start of buf, as flat views (row after row: a reshape is a call that
    costs more than a step's arithmetic on it): (dt, p, inertia 3×3, inertia_inv 3×3, drag, rpos n×3, raxis n×3,
    reff, contacts m×3, socp, ocvp). Called from Python too, for the views a run changes (parameters, rotor
    efficiency)."""
    n, m, k = int(buf[0]), int(buf[1]), int(buf[2])
    at = 4
    p = buf[at:at + N_PARAMS]
    at += N_PARAMS
    inertia, inertia_inv, drag = buf[at:at + 9], buf[at + 9:at + 18], buf[at + 18:at + 21]
    at += 21
    rpos, raxis, reff = buf[at:at + 3 * n], buf[at + 3 * n:at + 6 * n], buf[at + 6 * n:at + 7 * n]
    at += 7 * n
    contacts = buf[at:at + 3 * m]
    at += 3 * m
    return buf[3], p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, buf[at:at + k], buf[at + k:at + 2 * k]


@numba.njit(cache=True, error_model="numpy")
def state_sizes(n):
    """For n rotors: (state size, output size, length of everything unpack_state views), as Layout's state_size and
    output_size."""
    size, outputs = ROTOR0 + n + 1, OUTPUT_ROTOR0 + 4 * n
    return size, outputs, size + n + CONTACT_SIZE + outputs + 5 * size


@numba.njit(cache=True, error_model="numpy")
def unpack_state(buf):
    """What changes, as views into buf after its constants: (x, u, contact, y, work: the five RK4 vectors, flat).
    Called from Python too, for the arrays Plant reads and writes."""
    n, m, k = int(buf[0]), int(buf[1]), int(buf[2])
    at = 4 + N_PARAMS + 21 + 7 * n + 3 * m + 2 * k  # past the constants
    size, outputs, _ = state_sizes(n)
    x = buf[at:at + size]
    u = buf[at + size:at + size + n]
    at += size + n
    contact = buf[at:at + CONTACT_SIZE]
    y = buf[at + CONTACT_SIZE:at + CONTACT_SIZE + outputs]
    at += CONTACT_SIZE + outputs
    return x, u, contact, y, buf[at:at + 5 * size]


def pack_constants(dt: float, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp) -> np.ndarray:
    """The stepper's array: counts (rotors, contact points, battery curve points), dt and the constants flat, then
    zeros for unpack_state's arrays."""
    n = len(rpos)
    parts = [np.array([n, len(contacts), len(socp), dt], dtype=float), p, inertia.ravel(),
             inertia_inv.ravel(), np.asarray(drag, dtype=float).ravel(), rpos.ravel(), raxis.ravel(), reff,
             contacts.ravel(), socp, ocvp, np.zeros(state_sizes(n)[2])]
    assert parts[4].size == 3 and len(p) == N_PARAMS and len(socp) == len(ocvp)
    return np.concatenate(parts)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _advance_buffer(buf, wind, n_steps, t0):
    dt, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp = unpack_constants(buf)
    x, u, contact, y, work = unpack_state(buf)
    advance(x, u, wind, n_steps, dt, t0, p, inertia, inertia_inv, drag, rpos, raxis, reff, contacts, socp, ocvp,
            contact, work, y)
    return x, y


@numba.njit(cache=True, error_model="numpy")
def advance_buffer(buf, wind, n_steps, t0):
    """advance() on the stepper's array (borrowed, see quadsitl.compiled: no reference counting inside)."""
    _advance_buffer(borrow(buf), borrow(wind), n_steps, t0)


@numba.njit(cache=True, error_model="numpy")
def advance_and_sense(buf, wind, n_steps, t0, sensor_buffer, t_us):
    """advance_buffer, then the sensor suite's sample of the new state at t_us (sitl.sensors.fast.sense): a HIL
    frame in one call. Returns the sample's flags (noise refills, GPS due).

    numba's cache of this function is keyed on this file alone: after changing sitl/sensors/fast.py in a working
    tree, delete the __pycache__ *.nbi/*.nbc files (a fresh install compiles anew)."""
    x, y = _advance_buffer(borrow(buf), borrow(wind), n_steps, t0)
    st, c, rows, out, blk = unpack_buffer(borrow(sensor_buffer))
    return sense(t_us, x, y, st, c, blk, rows, out)


def pack_parameters(model) -> np.ndarray:
    """The scalar parameter vector of a PlantModel, in the index order above."""
    a, env, bat = model.airframe, model.environment, model.battery
    prop, motor, ground = a.propulsion, a.motor, a.ground
    p = np.zeros(N_PARAMS)
    p[MASS], p[GRAV] = a.body.mass_kg, env.gravity_m_s2
    p[B], p[D], p[J], p[TAU] = prop.thrust_factor, prop.torque_factor, prop.rotor_inertia_kg_m2, prop.time_constant_s
    if motor is not None:
        p[R], p[KE], p[KQ], p[CV] = (motor.resistance_ohm, motor.back_emf_V_s_rad, motor.torque_constant_N_m_A,
                                     motor.viscous_friction_N_m_s_rad)
    p[CELLS], p[CAP_AS], p[RB] = bat.cells, bat.capacity_Ah * 3600.0, bat.internal_resistance_ohm
    p[SOC0], p[IAV] = bat.initial_soc, bat.avionics_current_A
    p[ELECTRIC] = 1.0 if model.electric else 0.0
    p[GROUND_ON], p[GROUND_DOWN] = (1.0 if env.ground else 0.0), env.ground_down_m
    p[KG], p[CG], p[MU] = ground.stiffness_N_m, ground.damping_N_s_m, ground.friction_coefficient
    p[CONTACT_REACH] = float(np.linalg.norm(model.contacts, axis=1).max())
    return p


class FastStepper:
    """ReferenceStepper's interface (it owns x, u and contact; advance returns y), backed by the compiled kernel.

    Its y is one array, rewritten by every advance: copy it to keep it.
    """

    def __init__(self, model, dt: float):
        self.dt = dt
        self.buffer = pack_constants(dt, pack_parameters(model), np.ascontiguousarray(model.inertia),
                                     np.ascontiguousarray(model.inertia_inv), model.drag,
                                     np.ascontiguousarray(model.rotor_positions),
                                     np.ascontiguousarray(model.spin_axes), np.ones(model.layout.rotors),
                                     np.ascontiguousarray(model.contacts),
                                     np.array(model.battery.soc_points, dtype=float),
                                     np.array(model.battery.ocv_per_cell_V, dtype=float))
        # views for what changes during a run; faults scale a rotor's thrust and torque
        constants = unpack_constants(self.buffer)
        self.p, self.rotor_efficiency = constants[1], constants[7]
        self.x, self.u, self.contact, self.y, _ = unpack_state(self.buffer)

    @property
    def battery_resistance(self) -> float:
        return float(self.p[RB])

    def set_battery_resistance(self, ohm: float) -> None:
        self.p[RB] = ohm

    def advance(self, wind, n_steps, t0):
        advance_buffer(self.buffer, wind, n_steps, t0)
        return self.y
