"""The seeds' published scenarios and the conservation checks, each returning rows and a trace to plot.

Sign conventions are converted here, at the edge, and nowhere else:
- seed 000 (z up; Table 1 and §5): positive roll raises the right rotor, positive pitch raises the back rotor, positive
  yaw turns the body counter-clockwise seen from above, z points up. In FRD/NED terms that is
  (roll, pitch, yaw, z)_seed000 = (−roll, −pitch, −yaw, −down).
- seed 001 (z up, eqs 16–18): vertical acceleration and speed are positive upwards, = −(NED down components).
Angles of the open-loop tumbles are read as rotation angles about one body axis, 2·atan2(q_axis, q_w) unwrapped, since
Euler angles wrap and go singular as the body turns over and over.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.rotations import quat_to_dcm
from sitl import electrics
from sitl.airframe import Airframe, load_airframe
from sitl.battery import ideal_supply
from sitl.environment import Environment
from tools.validation.report import Row, Trace
from sitl.vehicle import Plant

RPS = 2 * math.pi  # rad/s per rev/s
SEED001_GRAVITY = 9.81  # Table 2
FREE_SPACE = Environment(drag=False, ground=False)  # the seeds' open-loop runs: no air drag (seed 000 §3.1), no ground


def _rotation_angle(q: np.ndarray, axis: int) -> float:
    return 2.0 * math.atan2(q[1 + axis], q[0])


def _run(plant: Plant, seconds: float, record: Callable[[Plant], list[float]], every: int = 10):
    """Step the plant for a time, recording a row of values every `every` steps (including t = 0)."""
    steps = int(round(seconds / plant.dt))
    times, rows = [plant.time_s], [record(plant)]
    for k in range(0, steps, every):
        plant.step(min(every, steps - k))
        times.append(plant.time_s)
        rows.append(record(plant))
    return np.array(times), np.array(rows)


def _airborne(airframe: Airframe, environment: Environment = FREE_SPACE) -> Plant:
    plant = Plant(airframe, environment)
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -100.0)))
    return plant


# --- seed 000 -----------------------------------------------------------------------------------------------------

def seed000_free_fall() -> tuple[list[Row], Trace]:
    plant = _airborne(load_airframe("hossain2010"))
    plant.set_thrust(np.zeros(4))
    t, rec = _run(plant, 1.0, lambda p: [-p.velocity_ned[2], *(abs(_rotation_angle(p.attitude, i)) for i in range(3)),
                                         np.linalg.norm(p.velocity_ned[:2])])
    rows = [
        Row("seed000_free_fall", "vertical speed at 1 s, z up (m/s)", -9.8, rec[-1, 0], 0.05),
        Row("seed000_free_fall", "largest roll/pitch/yaw (rad)", 0.0, float(rec[:, 1:4].max()), 1e-9),
        Row("seed000_free_fall", "largest horizontal speed (m/s)", 0.0, float(rec[:, 4].max()), 1e-9),
    ]
    return rows, Trace("seed000_free_fall", "Seed 000 Fig. 8: free fall, zero thrust", t.tolist(),
                       {"Vz up (m/s)": rec[:, 0].tolist()}, "m/s")


def _seed000_open_loop(name: str, thrusts: tuple[float, float, float, float], axis: int, figure: str) -> tuple[list[Row], Trace]:
    """Roll (axis 0), pitch (1) or yaw (2) from unequal thrusts (front, right, back, left), as seed 000 Figs 9–11."""
    airframe = load_airframe("hossain2010")
    plant = _airborne(airframe)
    plant.set_thrust(np.array(thrusts))
    t, rec = _run(plant, 2.0, lambda p: [*(-_rotation_angle(p.attitude, i) for i in range(3)), -p.position_ned[2] - 100.0,
                                         p.position_ned[0], p.position_ned[1], *(2 * abs(p.attitude[1 + i])
                                                                                 for i in range(3))], every=5)
    rec[:, axis] = np.unwrap(rec[:, axis] * 0.5) * 2.0  # unwrap the half-angle: 2·atan2 jumps by 4π
    inertia = np.diag(airframe.body.inertia_kg_m2)
    arm = airframe.rotors[0].position_m[0]
    front, right, back, left = thrusts
    torque_seed = {0: arm * (right - left), 1: arm * (back - front),
                   2: (right + left) - (front + back)}[axis]  # λ = 1; CW right/left spin the body CCW
    accel = torque_seed / inertia[axis]
    i_half = int(np.argmin(np.abs(t - 0.5)))
    i_one = int(np.argmin(np.abs(t - 1.0)))
    label = ("roll", "pitch", "yaw")[axis]
    rows = [
        Row(name, f"{label} at 0.5 s (rad), ½·(ΔM/I)·t²", 0.5 * accel * 0.25, rec[i_half, axis], 0.005 * abs(accel) * 0.25),
        Row(name, f"{label} at 1.0 s (rad), ½·(ΔM/I)·t²", 0.5 * accel * 1.0, rec[i_one, axis], 0.005 * abs(accel)),
    ]
    # the coupling the seed describes: the other two axes stay still (their quaternion components stay zero)
    others = [6 + i for i in range(3) if i != axis]
    rows.append(Row(name, f"largest rotation about the {' and '.join(('roll', 'pitch', 'yaw')[i - 6] for i in others)}"
                          " axes (rad)", 0.0, float(rec[:, others].max()), 1e-6))
    total = sum(thrusts)
    climb = 0.5 * (total / airframe.body.mass_kg - plant.model.environment.gravity_m_s2) * 4.0
    if axis == 2:  # the yaw case climbs: seed 000 §5 reports about 0.38–0.4 m in 2 s
        rows.append(Row(name, "height gained in 2 s (m)", 0.39, rec[-1, 3], 0.01))
        rows.append(Row(name, "height gained in 2 s vs ½·(ΣT/m − g)·t² (m)", climb, rec[-1, 3], 1e-6))
        rows.append(Row(name, "largest horizontal displacement (m)", 0.0, float(np.abs(rec[:, 4:6]).max()), 1e-6))
    else:  # "no movement in the direction of the x-axis except the angular motion" (roll); y for pitch
        along = 4 if axis == 0 else 5
        rows.append(Row(name, f"largest {'x' if axis == 0 else 'y'} displacement (m)", 0.0,
                        float(np.abs(rec[:, along]).max()), 1e-6))
    series = {f"{label} sim (rad)": rec[:, axis].tolist(), f"{label} ½(ΔM/I)t²": (0.5 * accel * t**2).tolist()}
    return rows, Trace(name, f"Seed 000 {figure}: thrusts (F,R,B,L) = {thrusts} N", t.tolist(), series, "rad")


def seed000_roll():
    return _seed000_open_loop("seed000_roll", (1.0, 1.5, 1.0, 0.5), 0, "Fig. 9")


def seed000_pitch():
    return _seed000_open_loop("seed000_pitch", (0.5, 1.0, 1.5, 1.0), 1, "Fig. 10")


def seed000_yaw():
    return _seed000_open_loop("seed000_yaw", (1.0, 1.5, 1.0, 1.5), 2, "Fig. 11")


# --- seed 001 -----------------------------------------------------------------------------------------------------

def _idrissi_speed_commanded() -> Airframe:
    """Seed 001 commands rotor speeds directly (§4, Table 4): the airframe with its rotors in speed mode."""
    airframe = load_airframe("idrissi2020")
    return replace(airframe, propulsion=replace(airframe.propulsion, input_mode="speed", time_constant_s=0.0))


def seed001_lift() -> tuple[list[Row], Trace]:
    airframe = _idrissi_speed_commanded()
    env = replace(FREE_SPACE, gravity_m_s2=SEED001_GRAVITY)
    rows, series, t = [], {}, None
    for label, rps, seed_accel in (("hover", 85.61, 0.0), ("climb", 88.9, 0.77), ("descend", 79.6, -1.33)):
        plant = _airborne(airframe, env)
        plant.set_rotor_speed(np.full(4, rps * RPS))
        t, rec = _run(plant, 2.0, lambda p: [-p.velocity_ned[2], -p.position_ned[2] - 100.0])
        accel = rec[-1, 0] / 2.0
        rows.append(Row("seed001_lift", f"{label}: {rps} rev/s per motor, vertical accel (m/s²)", seed_accel, accel,
                        0.01))
        series[f"{label} {rps} rev/s: height (m)"] = rec[:, 1].tolist()
    return rows, Trace("seed001_lift", "Seed 001 Fig. 4(a,b): equal rotor speeds", t.tolist(), series, "m")


def seed001_sinusoidal_lift() -> tuple[list[Row], Trace]:
    """Fig. 4(c,d): every motor's thrust swings between 0 and 15 N together; the vehicle sinks near 0 N, lifts near 15."""
    airframe = _idrissi_speed_commanded()
    env = replace(FREE_SPACE, gravity_m_s2=SEED001_GRAVITY)
    plant = _airborne(airframe, env)
    period = 4.0
    b, m, g = airframe.propulsion.thrust_factor, airframe.body.mass_kg, SEED001_GRAVITY

    def thrust(t):
        return 7.5 * (1 - math.cos(2 * math.pi * t / period))

    times, accel, heights, commanded = [], [], [], []
    dt_cmd = 0.002
    for k in range(int(period * 2 / dt_cmd)):
        t = k * dt_cmd
        plant.set_rotor_speed(np.full(4, math.sqrt(thrust(t + dt_cmd / 2) / b)))
        plant.step(int(round(dt_cmd / plant.dt)))
        times.append(plant.time_s)
        accel.append(-plant.acceleration_ned[2])
        heights.append(-plant.position_ned[2] - 100.0)
        commanded.append(thrust(plant.time_s))
    times, accel = np.array(times), np.array(accel)
    expected = 4 * np.array([thrust(t) for t in times]) / m - g
    crossing_expected = period / (2 * math.pi) * math.acos(1 - (m * g / 4) / 7.5)
    sign_change = times[np.argmax(accel > 0)]
    rows = [
        Row("seed001_sinusoidal_lift", "vertical accel at 0 N (m/s²)", -g, float(np.interp(period, times, accel)), 0.05),
        Row("seed001_sinusoidal_lift", "vertical accel at 15 N per motor (m/s²)", 60 / m - g,
            float(np.interp(period / 2, times, accel)), 0.05),
        Row("seed001_sinusoidal_lift", "time the vehicle starts to lift: thrust = m·g/4 (s)", crossing_expected,
            float(sign_change), 0.005),
        Row("seed001_sinusoidal_lift", "largest |accel − (4T/m − g)| (m/s²)", 0.0, float(np.abs(accel - expected).max()),
            0.05),
    ]
    series = {"vertical accel (m/s²)": accel.tolist(), "thrust per motor (N)": commanded, "height (m)": heights}
    return rows, Trace("seed001_sinusoidal_lift", "Seed 001 Fig. 4(c,d): thrust 0–15 N per motor", times.tolist(),
                       series, "")


def _seed001_tilt(name: str, motor: int, axis: int) -> tuple[list[Row], Trace]:
    """Fig. 5: all motors at 5 N, one motor ±0.2 N sinusoidally; compare with the single-axis analytic response."""
    airframe = _idrissi_speed_commanded()
    env = replace(FREE_SPACE, gravity_m_s2=SEED001_GRAVITY)
    plant = _airborne(airframe, env)
    b = airframe.propulsion.thrust_factor
    amp, freq, base = 0.2, 0.5, 5.0
    w = 2 * math.pi * freq
    inertia = np.diag(airframe.body.inertia_kg_m2)[axis]
    r = np.array(airframe.rotors[motor].position_m)
    lever = -r[1] if axis == 0 else r[0]  # roll moment of a thrust at r: −y·T; pitch: +x·T (FRD)
    times, angles, lateral = [], [], []
    dt_cmd = 0.002
    for k in range(int(2.0 / dt_cmd)):
        t = k * dt_cmd
        thrusts = np.full(4, base)
        thrusts[motor] += amp * math.sin(w * (t + dt_cmd / 2))
        plant.set_rotor_speed(np.sqrt(thrusts / b))
        plant.step(int(round(dt_cmd / plant.dt)))
        times.append(plant.time_s)
        angles.append(_rotation_angle(plant.attitude, axis))
        lateral.append(plant.velocity_ned[1 - axis])
    times = np.array(times)
    analytic = lever * amp / inertia * (times / w - np.sin(w * times) / w**2)
    i1 = int(np.argmin(np.abs(times - 1.0)))
    label = ("roll", "pitch")[axis]
    side = ("right", "front")[axis]
    rows = [
        Row(name, f"{label} at 1 s, motor {motor + 1} ({side}) +0.2·sin (rad)", float(analytic[i1]), float(angles[i1]),
            0.02 * abs(analytic[i1])),
        Row(name, f"{label} at 2 s (rad)", float(analytic[-1]), float(angles[-1]), 0.02 * abs(analytic[-1])),
        # the translation coupled to the tilt: roll > 0 (right side down) drives +y, pitch > 0 (nose up) drives −x
        Row(name, f"sign of {'y' if axis == 0 else '−x'} velocity × sign of {label} at 2 s", 1.0,
            float(np.sign(lateral[-1]) * np.sign(angles[-1]) * (1 if axis == 0 else -1)), 0.0),
    ]
    series = {f"{label} sim (rad)": angles, f"{label} analytic (rad)": analytic.tolist()}
    return rows, Trace(name, f"Seed 001 Fig. 5: motor {motor + 1} at 5 ± 0.2 N, 0.5 Hz", times.tolist(), series, "rad")


def seed001_roll():
    return _seed001_tilt("seed001_roll", 0, 0)


def seed001_pitch():
    return _seed001_tilt("seed001_pitch", 1, 1)


# --- seed 002 -----------------------------------------------------------------------------------------------------

def _motor_bench(voltage: float) -> Plant:
    """The BN12 motors of idrissi2020 on a stiff 12 V supply, duty = V/12: a motor test stand."""
    airframe = load_airframe("idrissi2020")
    airframe = replace(airframe, battery=ideal_supply(12.0))
    plant = _airborne(airframe)
    plant.set_duty(np.full(4, voltage / 12.0))
    return plant


def seed002_motor() -> tuple[list[Row], Trace]:
    airframe = load_airframe("idrissi2020")
    motor, prop = airframe.motor, airframe.propulsion
    rows, series, t = [], {}, None
    ratios = []
    for volts in (6.0, 9.0, 12.0):
        plant = _motor_bench(volts)
        t, rec = _run(plant, 1.5, lambda p: [p.rotor_speeds[0], p.rotor_thrusts[0]], every=1)
        steady = electrics.steady_state_speed(volts, motor, prop.torque_factor)
        rows.append(Row("seed002_motor", f"steady speed at {volts:g} V: Ke·Ω + (R·d/Kq)·Ω² = V (rad/s)", steady,
                        rec[-1, 0], 1e-3 * steady))
        ratios.append(rec[-1, 1] / rec[-1, 0] ** 2)
        series[f"Ω at {volts:g} V (rad/s)"] = rec[:, 0].tolist()
        if volts == 12.0:
            # the step response of eq. 8.5 from rest: a Riccati equation with roots Ω1 > 0 > Ω2
            a = motor.torque_constant_N_m_A / (prop.rotor_inertia_kg_m2 * motor.resistance_ohm)
            c = motor.resistance_ohm * prop.torque_factor / motor.torque_constant_N_m_A
            disc = math.sqrt(motor.back_emf_V_s_rad**2 + 4 * c * volts)
            w1, w2 = (-motor.back_emf_V_s_rad + disc) / (2 * c), (-motor.back_emf_V_s_rad - disc) / (2 * c)
            lam = a * c * (w1 - w2)
            e = np.exp(-lam * t)
            exact = w1 * (1 - e) / (1 - (w1 / w2) * e)
            t63_exact = float(np.interp(0.632 * w1, exact, t))
            t63_sim = float(np.interp(0.632 * rec[-1, 0], rec[:, 0], t))
            rows.append(Row("seed002_motor", "12 V step: time to 63.2 % of Ω_ss (s)", t63_exact, t63_sim, 1e-3))
            rows.append(Row("seed002_motor", "12 V step: largest |Ω − Ω_exact(t)| / Ω_ss", 0.0,
                            float(np.abs(rec[:, 0] - exact).max() / w1), 1e-4))
            series["Ω exact at 12 V (rad/s)"] = exact.tolist()
    rows.append(Row("seed002_motor", "thrust/Ω² spread over 6, 9, 12 V (relative)", 0.0,
                    float((max(ratios) - min(ratios)) / np.mean(ratios)), 1e-9))
    rows.append(Row("seed002_motor", "thrust/Ω² = b (N s²)", prop.thrust_factor, float(np.mean(ratios)),
                    1e-9 * prop.thrust_factor))
    return rows, Trace("seed002_motor", "Seed 002 eq. 8.5: BN12 motor speed, voltage steps from rest", t.tolist(),
                       series, "rad/s")


# --- conservation -------------------------------------------------------------------------------------------------

def conservation_spin() -> tuple[list[Row], Trace]:
    """A torque-free tumbling body with a full inertia tensor keeps its angular momentum and energy over 60 s."""
    airframe = load_airframe("hossain2010")
    inertia = ((0.03, 0.002, -0.001), (0.002, 0.04, 0.003), (-0.001, 0.003, 0.06))
    airframe = replace(airframe, body=replace(airframe.body, inertia_kg_m2=inertia))
    plant = Plant(airframe, FREE_SPACE)
    plant.reset(plant.model.initial_state(body_rates=(0.3, 2.0, 0.4)))  # near the intermediate axis: it tumbles
    plant.set_thrust(np.zeros(4))
    big_i = np.array(inertia)

    def invariants(p: Plant):
        w = p.body_rates
        h_world = quat_to_dcm(p.attitude) @ (big_i @ w)
        return [*h_world, 0.5 * w @ big_i @ w, *w]

    t, rec = _run(plant, 60.0, invariants, every=50)
    h0, e0 = rec[0, 0:3], rec[0, 3]
    dh = float(np.linalg.norm(rec[:, 0:3] - h0, axis=1).max() / np.linalg.norm(h0))
    de = float(np.abs(rec[:, 3] - e0).max() / e0)
    rows = [
        Row("conservation_spin", "angular momentum drift over 60 s, |ΔH|/|H|", 0.0, dh, 1e-6),
        Row("conservation_spin", "kinetic energy drift over 60 s, |ΔE|/E", 0.0, de, 1e-6),
        Row("conservation_spin", "with two CCW rotors spinning (gyroscopic): |Δ(Iω + h_r)|/|H| over 60 s", 0.0,
            _gyroscopic_drift(), 1e-6),
    ]
    series = {"ωx (rad/s)": rec[:, 4].tolist(), "ωy (rad/s)": rec[:, 5].tolist(), "ωz (rad/s)": rec[:, 6].tolist()}
    return rows, Trace("conservation_spin", "Torque-free tumble, full inertia tensor", t.tolist(), series, "rad/s")


def _gyroscopic_drift() -> float:
    """Body plus spinning rotors, no external torque: the total angular momentum I·ω + h_r is constant in the world.

    Only the rotors' momentum matters here, so thrust and drag factors are made negligible; the front and back rotors
    spin at a held speed and the body starts tumbling, which makes the rotors precess (seed 001 eq. 8).
    """
    airframe = load_airframe("hossain2010")
    prop = replace(airframe.propulsion, input_mode="speed", thrust_factor=1e-18, torque_factor=1e-18,
                   rotor_inertia_kg_m2=1e-3, max_speed_rad_s=200.0)
    airframe = replace(airframe, propulsion=prop)
    plant = Plant(airframe, FREE_SPACE)
    speeds = np.array([100.0, 0.0, 100.0, 0.0])
    plant.reset(plant.model.initial_state(body_rates=(1.0, 0.5, 0.2), rotor_speeds=speeds))
    plant.set_rotor_speed(speeds)
    inertia = np.array(airframe.body.inertia_kg_m2)
    h_rotor = 1e-3 * (speeds[:, None] * plant.model.spin_axes).sum(axis=0)

    def momentum(p: Plant):
        return quat_to_dcm(p.attitude) @ (inertia @ p.body_rates + h_rotor)

    _, rec = _run(plant, 60.0, lambda p: list(momentum(p)), every=50)
    return float(np.linalg.norm(rec - rec[0], axis=1).max() / np.linalg.norm(rec[0]))


def conservation_hover() -> tuple[list[Row], Trace]:
    """The default vehicle's hover: the duty that holds altitude gives Σ thrust = m·g (electrics, battery and all)."""
    airframe = load_airframe("default")
    env = Environment(ground=False)
    m, g = airframe.body.mass_kg, env.gravity_m_s2
    lo, hi = 0.0, 1.0
    for _ in range(40):  # bisect on the duty whose settled vertical acceleration is zero
        duty = 0.5 * (lo + hi)
        plant = Plant(airframe, env)
        speed = math.sqrt(m * g / 4 / airframe.propulsion.thrust_factor)
        plant.reset(plant.model.initial_state(position_ned=(0, 0, -50), rotor_speeds=np.full(4, speed)))
        plant.set_duty(np.full(4, duty))
        plant.step(500)
        if -plant.acceleration_ned[2] > 0:
            hi = duty
        else:
            lo = duty
    thrust = float(plant.rotor_thrusts.sum())
    rows = [
        Row("conservation_hover", "default airframe: Σ thrust at hover / (m·g)", 1.0, thrust / (m * g), 1e-4),
        Row("conservation_hover", "default airframe: hover duty (for the record)", duty, duty, 1.0),
    ]
    plant = _airborne(load_airframe("hossain2010"))
    plant.set_thrust(np.full(4, 0.5 * STANDARD_GRAVITY / 4))
    plant.step(2000)
    rows.append(Row("conservation_hover", "hossain2010: T = m·g/4 per rotor, drift after 2 s (m)", 0.0,
                    float(np.linalg.norm(plant.position_ned - (0, 0, -100))), 1e-9))
    return rows, Trace("conservation_hover", "hover", [0.0], {}, "")


SCENARIOS = (seed000_free_fall, seed000_roll, seed000_pitch, seed000_yaw, seed001_lift, seed001_sinusoidal_lift,
             seed001_roll, seed001_pitch, seed002_motor, conservation_spin, conservation_hover)


# --- seed 000 closed loop -----------------------------------------------------------------------------------------

def _settle_time(t: np.ndarray, x: np.ndarray, target: float, band: float) -> float:
    """First time after which |x − target| stays within band."""
    outside = np.nonzero(np.abs(x - target) > band)[0]
    if len(outside) == 0:
        return 0.0
    return float(t[outside[-1] + 1]) if outside[-1] + 1 < len(t) else math.inf


def seed000_closed_loop() -> tuple[list[Row], Trace]:
    """Fig. 12: from roll 0.6, pitch 0.8, yaw 0.5 rad and 5 m, the four PID loops bring the vehicle level, to yaw 0
    and to 2 m. Settling and overshoot are reported next to what the figure shows; the final state is checked."""
    from tools.validation.seed000_control import Seed000Controller, Seed000Gains, routh_margin
    from quadsitl.rotations import quat_from_euler, quat_to_euler

    airframe = load_airframe("hossain2010")
    gains = Seed000Gains.from_airframe(airframe)
    plant = _airborne(airframe)
    # seed angles (roll, pitch, yaw) = (0.6, 0.8, 0.5) are FRD (−0.6, −0.8, −0.5); 5 m up
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -5.0), attitude=quat_from_euler(-0.6, -0.8, -0.5)))
    controller = Seed000Controller(gains, airframe.body.mass_kg)
    dt, seconds = plant.dt, 60.0
    times, rec = [], []
    for k in range(int(seconds / dt)):
        r, p, y = quat_to_euler(plant.attitude)
        state = (-r, -p, -y, -plant.position_ned[2])
        plant.set_thrust(controller.update(*state, target_height=2.0, dt=dt))
        plant.step(1)
        if k % 10 == 0:
            times.append(plant.time_s)
            rec.append(state)
    t, rec = np.array(times), np.array(rec)
    name = "seed000_closed_loop"
    rows = []
    for i, (label, start, fig_settle) in enumerate((("roll", 0.6, 0.2), ("pitch", 0.8, 0.2), ("yaw", 0.5, 0.3))):
        settle = _settle_time(t, rec[:, i], 0.0, 0.02 * abs(start) + 0.01)
        overshoot = float(max(0.0, -np.sign(start) * rec[:, i].min() if start > 0 else rec[:, i].max()))
        rows += [
            Row(name, f"{label}: settling time to ±2 % (s), figure ≈", fig_settle, settle, math.inf),
            Row(name, f"{label}: overshoot past 0 (rad), figure ≈", 0.0, overshoot, math.inf),
            Row(name, f"{label} at 60 s (rad)", 0.0, float(rec[-1, i]), 0.01),
        ]
    height_settle = _settle_time(t, rec[:, 3], 2.0, 0.06)
    rows += [
        Row(name, "height: settling time to ±2 % of the 3 m step (s), figure ≈", 0.4, height_settle, math.inf),
        Row(name, "height: undershoot below 2 m (m), figure ≈", 0.5, float(max(0.0, 2.0 - rec[:, 3].min())), math.inf),
        Row(name, "height at 60 s (m)", 2.0, float(rec[-1, 3]), 0.05),
    ]
    izz, m = airframe.body.inertia_kg_m2[2][2], airframe.body.mass_kg
    for label, inertia in (("yaw", izz), ("height", m)):
        rows.append(Row(name, f"{label} loop with the printed Ki: Routh–Hurwitz margin (> 0 = stable)", 0.0,
                        routh_margin(inertia, *gains.yaw_height), math.inf))
    series = {"roll (rad)": rec[:, 0].tolist(), "pitch (rad)": rec[:, 1].tolist(), "yaw (rad)": rec[:, 2].tolist(),
              "height (m)": rec[:, 3].tolist()}
    return rows, Trace(name, "Seed 000 Fig. 12: closed loop from (0.6, 0.8, 0.5 rad, 5 m)", t.tolist(), series, "")


SCENARIOS = SCENARIOS + (seed000_closed_loop,)
