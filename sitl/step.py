"""One physics step of the plant, and the plant process's one compiled call: a HIL frame.

`derivative` reads as the pipeline, each stage a call into its own file:

    battery open-circuit voltage (battery.py) → ESC duty and DC motor electrics on the shared bus (electrics.py) →
    rotor thrust, drag torque and angular momentum (rotor.py) → drag against the air and ground contact
    (environment.py) → Newton–Euler with the rotors' gyroscopic term (body.py)

`frame`, the kernel, integrates it with classic RK4, n_steps with the command and wind held, each step followed by
`constrain`: what the integrator cannot do (a unit quaternion, rotor speeds ≥ 0, never deeper than MAX_PENETRATION_M
into the ground, touchdowns recorded); then it takes the sensor suite's sample of the new state
(sitl/sensors/suite.py). The RK4 loop is written in the kernel itself: every function numba compiles on its own is
compiled again inside each caller's machine code, so each level of composition costs cold compile time.

Everything lives in plain float arrays: the plant's one buffer (constants, then state x, rotor input u, contact
record, outputs y, RK4 work: see `plant_views`) and the sensor suite's (sitl/sensors/suite.py). One array per side,
because every array passed from Python costs ~0.1 µs and a frame is four steps of ~0.3 µs. The constants are read into
a named tuple once per call: a value the compiler reads once, where an array it must re-read after every store to
another view of the same buffer. Layouts of x, y and the contact record: sitl/state.py.

With NUMBA_DISABLE_JIT=1 all of it runs as plain Python: the readable reference, the same source.
"""

from __future__ import annotations

from collections import namedtuple

from quadsitl.compiled import borrow, kernel, stage
from quadsitl.rotations import rotation_matrix
from sitl import battery, body, electrics, environment, rotor, state
from sitl.environment import LIFTOFF_CLEARANCE_M, MAX_PENETRATION_M
from sitl.sensors.suite import sense
from sitl.state import CONTACT_SIZE, OUTPUT_ROTOR0, ROTOR0

# The model's constants, SI: body (kg, m/s², N·s²/m² per axis, kg·m² rows), rotor (b N·s², d N·m·s², J kg·m², τ s),
# motor (R Ω, Ke V·s/rad, Kq N·m/A, c N·m·s/rad), battery (cells, A·s, Ω, initial SoC, avionics A), switches (1/0),
# ground (NED depth m, N/m, N·s/m, μ per point; the farthest contact point from the CG, m).
Constants = namedtuple("Constants", [
    "mass", "gravity", "drag", "inertia", "inertia_inv",
    "b", "d", "j_rotor", "tau",
    "r_motor", "k_e", "k_q", "c_viscous",
    "cells", "capacity_As", "r_batt", "initial_soc", "i_avionics",
    "electric", "ground", "ground_down", "stiffness", "damping", "friction", "contact_reach"])
N_CONSTANTS = 2 + 3 + 9 + 9 + 4 + 4 + 5 + 7  # the flat length: drag 3, inertia and its inverse 9 each
R_BATT = 33  # the flat index of r_batt (Plant.age_battery raises it during a run)
HEADER = 4  # the buffer's first values: rotors, contact points, battery curve points, dt


@stage
def read_constants(p) -> Constants:
    """The constants from their flat array p (N_CONSTANTS values, in Constants' order, matrices row after row)."""
    return Constants(
        p[0], p[1], (p[2], p[3], p[4]),
        ((p[5], p[6], p[7]), (p[8], p[9], p[10]), (p[11], p[12], p[13])),
        ((p[14], p[15], p[16]), (p[17], p[18], p[19]), (p[20], p[21], p[22])),
        p[23], p[24], p[25], p[26],
        p[27], p[28], p[29], p[30],
        p[31], p[32], p[33], p[34], p[35],
        p[36], p[37], p[38], p[39], p[40], p[41], p[42])


@stage
def state_sizes(n: int):
    """For n rotors: (state size, output size, length of the changing part of the buffer), as state.Layout."""
    size, outputs = ROTOR0 + n + 1, OUTPUT_ROTOR0 + 4 * n
    return size, outputs, size + n + CONTACT_SIZE + outputs + 3 * size


@stage
def plant_views(buf):
    """The plant's buffer as views: (dt, constants p, rotor positions (x, y, z per rotor), spin axes (same), rotor
    efficiency, contact points (x, y, z each), battery curve SoC points, OCV per cell at them; then what changes:
    x, u, contact record, y, the three RK4 work vectors). Flat, row after row: a reshape is a call that costs more
    than a step's arithmetic on it."""
    n, m, k = int(buf[0]), int(buf[1]), int(buf[2])
    at = HEADER
    p = buf[at:at + N_CONSTANTS]
    at += N_CONSTANTS
    positions, axes, efficiency = buf[at:at + 3 * n], buf[at + 3 * n:at + 6 * n], buf[at + 6 * n:at + 7 * n]
    at += 7 * n
    contacts = buf[at:at + 3 * m]
    at += 3 * m
    soc_points, ocv_points = buf[at:at + k], buf[at + k:at + 2 * k]
    at += 2 * k
    size, outputs, _ = state_sizes(n)
    x, u = buf[at:at + size], buf[at + size:at + size + n]
    at += size + n
    contact, y = buf[at:at + CONTACT_SIZE], buf[at + CONTACT_SIZE:at + CONTACT_SIZE + outputs]
    at += CONTACT_SIZE + outputs
    return (buf[3], p, positions, axes, efficiency, contacts, soc_points, ocv_points, x, u, contact, y,
            buf[at:at + 3 * size])


@stage
def derivative(x, u, wind, c, positions, axes, efficiency, contacts, soc_points, ocv_points, xdot, y, outputs):
    """ẋ at x into xdot, for rotor input u (ESC duty, or speed setpoints in rad/s) and the air's velocity wind (m/s,
    NED); the outputs into y too if `outputs` (the RK4 stages need none). Each stage: its own file."""
    n = len(u)
    dcm = rotation_matrix(x[6], x[7], x[8], x[9])
    omega_body = (x[10], x[11], x[12])
    electric = c.electric > 0.5

    # battery open-circuit voltage, then the bus the ESCs share
    soc = battery.state_of_charge(c.initial_soc, c.capacity_As, x[ROTOR0 + n])
    v_oc = battery.open_circuit_voltage(c.cells, soc, soc_points, ocv_points)
    if electric:
        duty_omega = duty_squared = 0.0
        for k in range(n):
            duty_omega += u[k] * x[ROTOR0 + k]
            duty_squared += u[k] * u[k]
        v_bus = electrics.bus_voltage(v_oc, c.r_batt, c.i_avionics, c.r_motor, c.k_e, duty_omega, duty_squared)
    else:
        v_bus = electrics.supply_voltage(v_oc, c.r_batt, c.i_avionics)
    i_batt = c.i_avionics

    # each rotor: motor electrics, thrust, drag torque, angular momentum (a damaged one gives `efficiency` of its
    # thrust and drag torque)
    thrust_sum = 0.0
    mx = my = mz = 0.0
    hx = hy = hz = 0.0
    hdx = hdy = hdz = 0.0
    for k in range(n):
        omega = x[ROTOR0 + k]
        thrust = efficiency[k] * rotor.thrust(c.b, omega)
        drag_torque = efficiency[k] * rotor.drag_torque(c.d, omega)
        if electric:
            current = electrics.armature_current(u[k], v_bus, c.k_e, omega, c.r_motor)
            shaft_torque = c.k_q * current
            omega_dot = electrics.speed_derivative(shaft_torque, drag_torque, c.c_viscous, omega, c.j_rotor)
            i_batt += u[k] * current
        else:  # speed/thrust modes: no motor electrics
            current = 0.0
            shaft_torque = drag_torque
            omega_dot = electrics.speed_lag(u[k], omega, c.tau)
        xdot[ROTOR0 + k] = omega_dot
        ax, ay, az = axes[3 * k], axes[3 * k + 1], axes[3 * k + 2]
        roll, pitch = rotor.thrust_moment(positions[3 * k], positions[3 * k + 1], thrust)
        thrust_sum += thrust
        mx += roll - drag_torque * ax
        my += pitch - drag_torque * ay
        mz -= drag_torque * az
        h, h_dot = rotor.angular_momentum(c.j_rotor, omega), rotor.angular_momentum(c.j_rotor, omega_dot)
        hx += h * ax
        hy += h * ay
        hz += h * az
        hdx += h_dot * ax
        hdy += h_dot * ay
        hdz += h_dot * az
        if outputs:
            y[OUTPUT_ROTOR0 + k] = u[k] * v_bus if electric else 0.0
            y[OUTPUT_ROTOR0 + n + k] = current
            y[OUTPUT_ROTOR0 + 2 * n + k] = thrust
            y[OUTPUT_ROTOR0 + 3 * n + k] = shaft_torque

    # environment: drag against the air-relative velocity (body axes), ground contact
    v_air = body.rotate_back(dcm, (x[3] - wind[0], x[4] - wind[1], x[5] - wind[2]))
    force_body = (environment.body_drag(c.drag[0], v_air[0]), environment.body_drag(c.drag[1], v_air[1]),
                  environment.body_drag(c.drag[2], v_air[2]) - thrust_sum)
    force_world = (0.0, 0.0, 0.0)
    if c.ground > 0.5 and x[2] + c.contact_reach > c.ground_down:  # else no contact point can reach the ground
        force_world, moment_ground = environment.ground_wrench(x[2], (x[3], x[4], x[5]), dcm, omega_body, contacts,
                                                               c.stiffness, c.damping, c.friction, c.ground_down)
        mx += moment_ground[0]
        my += moment_ground[1]
        mz += moment_ground[2]

    # rigid body
    accel = body.translational_acceleration(dcm, force_body, force_world, c.mass, c.gravity)
    omega_dot_body = body.angular_acceleration(c.inertia, c.inertia_inv, omega_body, (mx, my, mz), (hx, hy, hz),
                                               (hdx, hdy, hdz))
    q_dot = body.quaternion_derivative(x[6], x[7], x[8], x[9], x[10], x[11], x[12])
    for i in range(3):
        xdot[i] = x[3 + i]
        xdot[3 + i] = accel[i]
        xdot[10 + i] = omega_dot_body[i]
    for i in range(4):
        xdot[6 + i] = q_dot[i]
    xdot[ROTOR0 + n] = i_batt

    if outputs:  # specific force in body axes (what an accelerometer measures), NED acceleration, electrics
        specific = body.rotate_back(dcm, (accel[0], accel[1], accel[2] - c.gravity))
        for i in range(3):
            y[i] = specific[i]
            y[3 + i] = accel[i]
        y[6] = v_bus
        y[7] = i_batt
        y[8] = soc


RK4_NODES = (0.0, 0.5, 0.5, 1.0)  # classic RK4's Butcher tableau: where each stage is evaluated (× dt)
RK4_WEIGHTS = (1.0, 2.0, 2.0, 1.0)  # and its weight (÷ 6)


@stage
def constrain(x, n, c, contacts, contact, t, sink_rate):
    """After a step: unit quaternion, rotor speeds ≥ 0, the ground never passed through, touchdowns recorded (at
    sim time t s, with the sink rate m/s the step started with)."""
    norm = (x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]) ** 0.5
    for i in range(6, 10):
        x[i] /= norm
    for k in range(n):
        x[ROTOR0 + k] = max(x[ROTOR0 + k], 0.0)
    if c.ground < 0.5:
        return
    depth = environment.ground_depth(x[2], rotation_matrix(x[6], x[7], x[8], x[9]), contacts, c.ground_down)
    if depth > MAX_PENETRATION_M:
        x[2] -= depth - MAX_PENETRATION_M
        x[5] = min(x[5], 0.0)
    if contact[0] == 0.0 and depth > 0.0:  # touchdown
        contact[0] = 1.0
        contact[1] = sink_rate
        contact[2] += 1.0
        contact[3] = max(contact[3], sink_rate)
        contact[4] = t
    elif contact[0] == 1.0 and depth < -LIFTOFF_CLEARANCE_M:  # lift-off
        contact[0] = 0.0


# the kernel's cache follows the files of every stage function, and of state.py, whose constants it reads too
@kernel(state)
def frame(plant_buf, wind, n_steps, t0, sensor_buf, t_us):
    """The plant process's one compiled call: n_steps physics steps from sim time t0 s with the plant's rotor input
    and wind (m/s, NED) held, then, if sensor_buf is not empty, the sensor suite's sample of the new state at t_us
    (its flags: sitl.sensors.suite.sense). Both buffers are borrowed (quadsitl.compiled)."""
    buf, wind = borrow(plant_buf), borrow(wind)
    dt, p, positions, axes, efficiency, contacts, soc_points, ocv_points, x, u, contact, y, work = plant_views(buf)
    c = read_constants(p)
    n, size = len(u), len(x)
    k, xt, weighted = work[0:size], work[size:2 * size], work[2 * size:3 * size]
    instant = c.electric < 0.5 and c.tau == 0.0  # a speed setpoint without lag: Ω is the setpoint
    for step in range(n_steps):
        if instant:
            for r in range(n):
                x[ROTOR0 + r] = u[r]
        sink_rate = x[5]
        # classic RK4: x ← x + dt·(k1 + 2k2 + 2k3 + k4)/6, each kᵢ = ẋ at x + RK4_NODES[i]·dt·kᵢ₋₁ (one call of the
        # derivative in a loop, not four: the compiler inlines it once)
        for i in range(size):
            xt[i] = x[i]
            weighted[i] = 0.0
        for s in range(4):
            derivative(xt, u, wind, c, positions, axes, efficiency, contacts, soc_points, ocv_points, k, y, False)
            h = RK4_NODES[s + 1] * dt if s < 3 else 0.0
            for i in range(size):
                weighted[i] += RK4_WEIGHTS[s] * k[i]
                xt[i] = x[i] + h * k[i]
        for i in range(size):
            x[i] += dt / 6.0 * weighted[i]
        constrain(x, n, c, contacts, contact, t0 + (step + 1) * dt, sink_rate)
    derivative(x, u, wind, c, positions, axes, efficiency, contacts, soc_points, ocv_points, k, y, True)
    if len(sensor_buf) == 0:
        return 0
    return sense(t_us, x, y, borrow(sensor_buf))
