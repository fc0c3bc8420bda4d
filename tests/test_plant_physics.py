"""Ground contact, battery and electrics, drag and wind: physics truth, not attribute presence."""

import math
from dataclasses import replace

import numpy as np

from sitl.airframe import load_airframe
from sitl.environment import MAX_PENETRATION_M, Environment
from sitl.vehicle import Plant
from sitl.wind import DrydenWind, Gust


def _lowest_contact(plant):
    from quadsitl.rotations import quat_to_dcm

    return float(np.max(plant.model.contacts @ quat_to_dcm(plant.attitude)[2]) + plant.position_ned[2])


def test_rests_on_the_ground_without_sinking(default_airframe):
    plant = Plant(default_airframe)
    plant.step(30_000)  # 30 s, motors off
    assert plant.on_ground
    assert abs(plant.velocity_ned).max() < 1e-6 and np.abs(plant.body_rates).max() < 1e-6
    deflection = default_airframe.body.mass_kg * 9.80665 / (4 * default_airframe.ground.stiffness_N_m)
    assert math.isclose(_lowest_contact(plant), deflection, rel_tol=0.02)
    # specific force at rest is the ground's push: −g along body z
    np.testing.assert_allclose(plant.specific_force_body, [0, 0, -9.80665], atol=1e-6)


def test_takes_off_and_lands_repeatedly_and_records_touchdown_speed(default_airframe):
    plant = Plant(default_airframe)
    for cycle in range(3):
        plant.set_command(np.full(4, 0.6))
        plant.step(1500)
        assert not plant.on_ground and plant.position_ned[2] < -1.0
        plant.set_command(np.full(4, 0.3))  # sink, then touch down
        for _ in range(20000):
            plant.step(10)
            if plant.on_ground:
                break
        assert plant.on_ground and plant.contact[2] == cycle + 1
        assert plant.last_touchdown_speed > 0.5
        plant.set_command(np.zeros(4))
        plant.step(3000)
        assert _lowest_contact(plant) < MAX_PENETRATION_M and np.linalg.norm(plant.velocity_ned) < 1e-3


def test_drop_touchdown_speed_is_free_fall_speed(default_airframe):
    plant = Plant(default_airframe, Environment(drag=False))
    plant.reset(plant.model.initial_state(position_ned=(0, 0, -2.0 - 0.12)))  # skids 2 m above ground
    plant.step(1000)
    assert math.isclose(plant.last_touchdown_speed, math.sqrt(2 * 9.80665 * 2.0), rel_tol=0.01)
    assert _lowest_contact(plant) <= MAX_PENETRATION_M + 1e-9  # never through the ground


def test_friction_holds_against_a_push_then_slides():
    airframe = load_airframe("default")
    plant = Plant(airframe)
    plant.step(500)
    plant.step(5000, wind_ned=np.array([5.0, 0.0, 0.0]))  # 5 m/s: drag 0.78 N < μ·m·g = 8.8 N
    assert abs(plant.position_ned[0]) < 0.01
    plant.step(1000, wind_ned=np.array([25.0, 0.0, 0.0]))  # 25 m/s: 19 N > 8.8 N: it slides
    assert plant.position_ned[0] > 0.05


def test_thrust_sags_with_the_battery_and_a_pack_runs_flat(default_airframe):
    def hover_thrust(soc):
        a = replace(default_airframe, battery=replace(default_airframe.battery, initial_soc=soc))
        p = Plant(a, Environment(ground=False))
        p.set_duty(np.full(4, 0.5))
        p.step(1000)
        return p.rotor_thrusts.sum(), p.battery_voltage, p

    full, v_full, _ = hover_thrust(1.0)
    low, v_low, _ = hover_thrust(0.1)
    assert v_low < v_full - 1.5 and low < 0.85 * full
    # the current drawn: Σ duty·i + avionics, integrated into the charge
    flat_thrust, _, p = hover_thrust(0.001)
    p.step(60000)  # a minute at up to 20 A drains the last 0.1 % (18 A·s) and then some
    assert p.state_of_charge < 0 and p.battery_voltage < 0.4 * v_full and p.rotor_thrusts.sum() < 0.25 * flat_thrust


def test_battery_current_and_charge_are_consistent(default_airframe):
    p = Plant(default_airframe, Environment(ground=False))
    p.set_duty(np.full(4, 0.5))
    p.step(10)
    drawn = 0.0
    for _ in range(1000):
        i_before = p.battery_current
        p.step(1)
        drawn += 0.5 * (i_before + p.battery_current) * p.dt
    assert math.isclose(p.charge_drawn_Ah * 3600 - drawn, p.x[p.layout.charge] - drawn, rel_tol=1e-12)
    duty_current = float(np.full(4, 0.5) @ p.motor_currents) + default_airframe.battery.avionics_current_A
    assert math.isclose(p.battery_current, duty_current, rel_tol=1e-9)
    v_oc = default_airframe.battery.open_circuit_voltage(p.state_of_charge)
    assert math.isclose(p.battery_voltage, v_oc - p.battery_current * 0.02, rel_tol=1e-6)


def test_drag_against_the_air_relative_velocity():
    """No gravity, rotors off, level body in wind: each axis's air-relative speed u obeys u̇ = −(C_D/m)·u|u|,
    so u(t) = u0 / (1 + (C_D/m)·u0·t)."""
    airframe = load_airframe("default")
    plant = Plant(airframe, Environment(ground=False, gravity_m_s2=0.0))
    wind = np.array([4.0, -3.0, 1.0])
    plant.step(60_000, wind_ned=wind)
    k = np.array(airframe.body.drag_coefficient_N_s2_m2) / airframe.body.mass_kg
    u = wind / (1 + k * np.abs(wind) * 60.0)
    np.testing.assert_allclose(plant.velocity_ned, wind - u, rtol=1e-6)


def test_dryden_wind_statistics_and_seeding():
    def series(seed):
        w = DrydenWind(mean_ned=(5.0, 0.0, 0.0), w20_m_s=8.0, rng=np.random.default_rng(seed))
        return np.array([w.velocity(k * 0.004, 30.0) for k in range(100_000)])

    a, b, c = series(1), series(1), series(2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    sigma_w = 0.1 * 8.0
    assert math.isclose(a[:, 2].std(), sigma_w, rel_tol=0.25)
    assert math.isclose(a[:, 0].mean(), 5.0, abs_tol=0.5)


def test_gust_ramps_in_and_out():
    w = DrydenWind(gusts=(Gust(10.0, 5.0, (0.0, 6.0, 0.0), ramp_s=1.0),))
    assert w.velocity(9.9, 10)[1] == 0.0
    assert math.isclose(w.velocity(10.5, 10)[1], 3.0)
    assert w.velocity(12.0, 10)[1] == 6.0
    assert w.velocity(15.1, 10)[1] == 0.0


# --- analytic cases, and the same source as plain Python -------------------------------------------------------

def test_free_fall_is_exact_and_the_accelerometer_reads_zero():
    """Gravity alone (no drag, no ground, rotors off): RK4 integrates z = ½·g·t² exactly; specific force is 0."""
    plant = Plant(load_airframe("hossain2010"), Environment(drag=False, ground=False))
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -100.0), velocity_ned=(1.0, 0.0, 0.0)))
    plant.set_thrust(np.zeros(4))
    plant.step(1500)  # 1.5 s
    t, g = plant.time_s, 9.80665
    np.testing.assert_allclose(plant.position_ned, [1.0 * t, 0.0, -100.0 + 0.5 * g * t * t], atol=1e-9)
    np.testing.assert_allclose(plant.velocity_ned, [1.0, 0.0, g * t], atol=1e-9)
    np.testing.assert_allclose(plant.specific_force_body, 0.0, atol=1e-12)
    np.testing.assert_allclose(plant.acceleration_ned, [0.0, 0.0, g], atol=1e-12)


def test_hover_thrust_holds_the_weight_and_a_roll_torque_gives_the_analytic_rate():
    """Thrust mode: four rotors at m·g/4 each hold the vehicle; adding ΔT on the left rotor and taking it from the
    right gives a pure roll torque 2·ΔT·l: ω̇x = 2·ΔT·l/Ixx and φ = ½·ω̇x·t² while small."""
    airframe = load_airframe("hossain2010")
    plant = Plant(airframe, Environment(drag=False, ground=False))
    plant.reset(plant.model.initial_state(position_ned=(0.0, 0.0, -50.0)))
    m, g = airframe.body.mass_kg, 9.80665
    hover = m * g / 4
    plant.set_thrust(np.full(4, hover))
    plant.step(1000)
    np.testing.assert_allclose(plant.position_ned, [0.0, 0.0, -50.0], atol=1e-9)
    np.testing.assert_allclose(plant.rotor_thrusts, hover, rtol=1e-12)
    positions = np.array([r.position_m for r in airframe.rotors])
    right, left = int(np.argmax(positions[:, 1])), int(np.argmin(positions[:, 1]))
    arm = positions[right, 1]
    thrusts = np.full(4, hover)
    delta = 0.05 * hover
    thrusts[left] += delta
    thrusts[right] -= delta
    plant.set_thrust(thrusts)
    plant.step(100)
    t = 0.1
    ixx = airframe.body.inertia_kg_m2[0][0]
    rate = 2 * delta * arm / ixx  # roll right (positive) when the left rotor pushes harder
    assert math.isclose(plant.body_rates[0], rate * t, rel_tol=1e-3)
    from quadsitl.rotations import quat_to_euler

    assert math.isclose(quat_to_euler(plant.attitude)[0], 0.5 * rate * t * t, rel_tol=1e-3)


_PLAIN_PYTHON_FLIGHT = """
import json, math
import numpy as np
import sitl.step
from quadsitl.geodesy import DEFAULT_HOME
from sitl.airframe import load_airframe
from sitl.environment import Environment
from sitl.sensors import SensorSuite
from sitl.vehicle import Plant

assert not hasattr(sitl.step.frame, "signatures"), "compiled, though NUMBA_DISABLE_JIT=1"
fall = Plant(load_airframe("default"), Environment(drag=False, ground=False))
fall.reset(fall.model.initial_state(position_ned=(0.0, 0.0, -10.0)))
fall.step(20)
hover = Plant(load_airframe("hossain2010"), Environment(ground=False))
hover.reset(hover.model.initial_state(position_ned=(0.0, 0.0, -10.0)))
hover.set_thrust(np.full(4, hover.model.airframe.body.mass_kg * 9.80665 / 4))
suite = SensorSuite({}, DEFAULT_HOME, np.random.default_rng(0), noise=False)
frame = suite.frame_stepper(hover, 4)(np.zeros(3), 4000)
print(json.dumps({"t": fall.time_s, "z": fall.x[2], "vz": fall.x[5], "charge": fall.x[fall.layout.charge],
                  "hover_z": hover.x[2], "accel": frame.accel, "pressure": frame.pressure_Pa}))
"""


def test_the_same_source_runs_as_plain_python():
    """NUMBA_DISABLE_JIT=1: the kernel and its stage functions run as the readable Python; the physics holds there
    too (free fall with the avionics draining the pack, hover at m·g, the sensors of it)."""
    import json
    import os
    import subprocess
    import sys

    from quadsitl import atmosphere
    from quadsitl.geodesy import DEFAULT_HOME

    proc = subprocess.run([sys.executable, "-c", _PLAIN_PYTHON_FLIGHT], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "NUMBA_DISABLE_JIT": "1"})
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    g = 9.80665
    assert math.isclose(r["z"], -10.0 + 0.5 * g * r["t"] ** 2, abs_tol=1e-12)
    assert math.isclose(r["vz"], g * r["t"], abs_tol=1e-12)
    battery = load_airframe("default").battery
    assert math.isclose(r["charge"], battery.avionics_current_A * r["t"], rel_tol=1e-9)  # rotors off: avionics only
    assert math.isclose(r["hover_z"], -10.0, abs_tol=1e-9)
    np.testing.assert_allclose(r["accel"], [0.0, 0.0, -g], atol=1e-9)  # hovering: the rotors' push, −g on body z
    assert math.isclose(r["pressure"], atmosphere.pressure_Pa(DEFAULT_HOME.alt_m + 10.0), rel_tol=1e-9)


def test_a_failed_rotor_and_an_aged_battery():
    """fail_rotor scales that rotor's thrust and drag torque (at its speed, T = eff·b·Ω²); age_battery takes capacity
    away at once and adds resistance: the terminal voltage is V_oc(SoC) − (R + ΔR)·I."""
    airframe = load_airframe("default")
    p = Plant(airframe, Environment(ground=False))
    p.reset(p.model.initial_state(position_ned=(0.0, 0.0, -50.0), rotor_speeds=np.full(4, 500.0)))
    p.fail_rotor(2, 0.3)
    p.age_battery(extra_resistance_ohm=0.1, capacity_loss=0.2)
    p.set_duty(np.full(4, 0.5))
    p.step(400)
    b = airframe.propulsion.thrust_factor
    omega = p.rotor_speeds
    np.testing.assert_allclose(p.rotor_thrusts, b * omega**2 * np.array([1.0, 1.0, 0.3, 1.0]), rtol=1e-12)
    assert omega[2] > omega[0]  # less drag torque on the damaged rotor: it spins faster at the same duty
    battery = airframe.battery
    # the capacity lost counts as charge drawn: 20 % at once, then what 0.4 s of flight draws
    drawn_in_flight = p.charge_drawn_Ah - 0.2 * battery.capacity_Ah
    assert 0.0 < drawn_in_flight * 3600 < 0.4 * 40.0
    assert math.isclose(p.state_of_charge, battery.initial_soc - p.charge_drawn_Ah / battery.capacity_Ah,
                        rel_tol=1e-12)
    v_oc = battery.open_circuit_voltage(p.state_of_charge)
    resistance = battery.internal_resistance_ohm + 0.1
    assert math.isclose(p.battery_voltage, v_oc - resistance * p.battery_current, rel_tol=1e-9)
