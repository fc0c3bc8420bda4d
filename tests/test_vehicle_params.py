"""The autopilot knows its vehicle only by parameters (PX4's names and scale), derived from a plant airframe."""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from autopilot.control.mixer import normalized_allocation
from autopilot.params import BY_NAME, Params
from autopilot.vehicle import load_params_file
from sitl.airframe import available_airframes, load_airframe
from tools.simulation import Simulation
from tools.vehicle_params import derive, params_text, rate_authority, write_params_file


def test_the_defaults_describe_the_default_airframe():
    derived = derive(load_airframe("default"))
    defaults = Params()
    assert {name: defaults[name] for name in derived} == derived


def test_allocation_is_normalized_as_px4_normalizes_it():
    # quad X, PX4 order: a full roll command asks ±√2/2 of each rotor, yaw ±1, thrust 1 (PX4's quad-x mix)
    x = load_airframe("default")
    mix = normalized_allocation([(r.position_m[0], r.position_m[1], 0.05 * r.spin) for r in x.rotors])
    assert np.abs(mix[:, 0:2]) == pytest.approx(np.full((4, 2), math.sqrt(0.5)), abs=1e-9)
    assert np.abs(mix[:, 2]) == pytest.approx(np.ones(4)) and mix[:, 3] == pytest.approx(np.ones(4))
    # plus frame: roll only on the lateral pair, at full differential
    plus = normalized_allocation([(0.2, 0.0, 1.0), (0.0, 0.2, -1.0), (-0.2, 0.0, 1.0), (0.0, -0.2, -1.0)])
    assert plus[:, 0] == pytest.approx([0.0, -1.0, 0.0, 1.0]) and plus[:, 1] == pytest.approx([1.0, 0.0, -1.0, 0.0])


def test_rate_gains_scale_with_the_vehicles_authority():
    # quad X: one unit of roll torque is 4 rotors × (L/√2) × (√2/2) × T_max = L·T_max·2 N·m on I_xx
    x = load_airframe("default")
    t_max, arm, ixx = x.propulsion.max_thrust_N, 0.25, x.body.inertia_kg_m2[0][0]
    assert rate_authority(x)[0] == pytest.approx(2 * arm * t_max / ixx, rel=1e-9)
    for name in available_airframes():
        airframe = load_airframe(name)
        p = derive(airframe)
        authority = rate_authority(airframe)
        assert p["MC_ROLLRATE_P"] * authority[0] == pytest.approx(18.0, rel=1e-5)  # the same loop in rad/s²
        assert p["MC_YAWRATE_P"] * authority[2] == pytest.approx(8.0, rel=1e-5)
        hover = airframe.body.mass_kg * 9.80665 / (airframe.rotor_count * airframe.propulsion.max_thrust_N)
        assert p["MPC_THR_HOVER"] == pytest.approx(hover, rel=1e-5)


def test_thrust_curve_fits_the_plant_motor_model():
    # the electric default: steady-state thrust fraction of command u is ≈ (1−f)·u + f·u² with the fitted f
    from sitl import electrics

    x = load_airframe("default")
    f = derive(x)["THR_MDL_FAC"]
    volts = x.battery.open_circuit_voltage(1.0)
    u = np.linspace(0.2, 1.0, 9)
    omega = np.array([electrics.steady_state_speed(v, x.motor, x.propulsion.torque_factor) for v in u * volts])
    assert (omega / omega[-1]) ** 2 == pytest.approx((1 - f) * u + f * u * u, abs=0.02)
    assert derive(load_airframe("hossain2010"))["THR_MDL_FAC"] == 0.0  # commanded by thrust: linear


def test_params_file_round_trips_in_qgroundcontrols_format(tmp_path):
    airframe = load_airframe("idrissi2020")
    path = tmp_path / "v.params"
    path.write_text(params_text(airframe, sysid=3))
    lines = [line.split("\t") for line in path.read_text().splitlines() if not line.startswith("#")]
    assert all(len(f) == 5 and f[0] == "3" and f[1] == "1" for f in lines)
    assert {f[2]: f[4] for f in lines}["CA_ROTOR_COUNT"] == "6" and {f[2]: f[4] for f in lines}["THR_MDL_FAC"] == "9"
    params = Params()
    name, _ = load_params_file(params, path)
    assert name == "idrissi2020"
    assert {k: params[k] for k in derive(airframe)} == derive(airframe)


def test_airframe_control_params_override_the_derived_ones(tmp_path):
    text = load_airframe("default").text + "\n[control.params]\nMC_ROLLRATE_P = 0.15\nMPC_XY_CRUISE = 3.0\n"
    path = tmp_path / "x.toml"
    path.write_text(text)
    p = derive(load_airframe(path))
    assert p["MC_ROLLRATE_P"] == 0.15 and p["MPC_XY_CRUISE"] == 3.0


def test_a_derived_file_is_reused_until_its_airframe_changes(tmp_path):
    airframe = tmp_path / "x.toml"
    airframe.write_text(load_airframe("default").text)
    path = write_params_file(str(airframe), tmp_path / "run", instance=2)
    assert path.name == "default_i2.params" and path.read_text().startswith("# Onboard parameters for Vehicle 3\n")
    mtime = path.stat().st_mtime_ns
    assert write_params_file(str(airframe), tmp_path / "run", instance=2).stat().st_mtime_ns == mtime  # reused
    path.write_text(path.read_text().replace("MC_ROLLRATE_P", "MC_PITCHRATE_P", 1))  # hand-edited
    # then the airframe changes: derived again
    airframe.write_text(airframe.read_text() + "\n[control.params]\nMPC_XY_CRUISE = 3.0\n")
    params = Params()
    load_params_file(params, write_params_file(str(airframe), tmp_path / "run", instance=2))
    assert params["MPC_XY_CRUISE"] == 3.0
    assert params["MC_ROLLRATE_P"] == derive(load_airframe(airframe))["MC_ROLLRATE_P"]
    stale = write_params_file(str(airframe), tmp_path / "run", instance=3)
    assert stale.read_text() != path.read_text() and "Vehicle 4" in stale.read_text()  # another sysid, another key


@pytest.mark.parametrize("content, fragment", [
    ("1\t1\tNO_SUCH_PARAM\t1.0\t9\n", "unknown parameter 'NO_SUCH_PARAM'"),
    ("1\t1\tMC_ROLLRATE_P\tfast\t9\n", "value 'fast' is not a number"),
    ("1\t1\tCA_ROTOR_COUNT\t2\t6\n", "CA_ROTOR_COUNT: 2 outside 4..8"),
    ("1\t1\tMC_ROLLRATE_P\n", "expected 'sysid compid NAME value type'"),
    (None, "cannot read it"),
])
def test_a_bad_params_file_is_one_line_and_exit_2(tmp_path, content, fragment):
    path = tmp_path / "bad.params"
    if content is not None:
        path.write_text("# a comment\n" + content)
    done = subprocess.run([sys.executable, "-m", "autopilot", "--params", str(path), "--no-param-file", "--no-gcs"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert fragment in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_autopilot_imports_nothing_of_the_plant_or_the_tools():
    code = textwrap.dedent("""
        import sys
        import autopilot.main, autopilot.control.cascade, autopilot.estimator.complementary
        import autopilot.gcs, autopilot.vehicle
        bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sitl', 'tools'))
        assert not bad, bad
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


@pytest.mark.stack
def test_an_autopilot_with_a_parameter_file_alone_flies_an_airframe_it_never_read(tmp_path):
    # a vehicle no shipped file describes: heavier, longer arms, more inertia, 3S; only the plant reads its TOML
    text = load_airframe("default").text
    text = text.replace("mass_kg = 1.5 ", "mass_kg = 2.1 ").replace("arm_length_m = 0.25 ", "arm_length_m = 0.3 ")
    text = text.replace("[[0.029125, 0.0, 0.0],\n                 [0.0, 0.029125, 0.0],",
                        "[[0.045, 0.0, 0.0],\n                 [0.0, 0.045, 0.0],")
    text = text.replace('name = "default"', 'name = "stretched"').replace("arm_length_m = 0.25\n",
                                                                         "arm_length_m = 0.3\n")
    frame = tmp_path / "stretched.toml"
    frame.write_text(text)
    airframe = load_airframe(frame)
    assert airframe.body.mass_kg == 2.1 and airframe.body.inertia_kg_m2[0][0] == 0.045
    assert all(math.hypot(*r.position_m[:2]) == pytest.approx(0.3) for r in airframe.rotors)
    with Simulation(airframe=str(frame), lockstep=True, seed=6, script="arm; takeoff 6; hold 8; land") as sim:
        command = sim._run.processes.autopilot.args
        assert str(frame) not in command and "--airframe" not in command  # the autopilot gets the parameters only
        params_path = command[command.index("--params") + 1]
        assert "CA_ROTOR0_PX\t0.212132\t9" in open(params_path).read()  # 0.3 m at 45°
        sim.wait_statustext("script: takeoff 6 done", timeout=60)
        t0 = sim.sim_time
        sim.wait_statustext("script: hold 8 done", timeout=30)
        heights = np.array([sim.start_position.d - s.d for s in sim.truth if t0 + 1.0 <= s.t <= t0 + 7.5])
        assert np.abs(heights - 6.0).max() < 0.3, f"height range {heights.min():.3f}..{heights.max():.3f}"
        sim.wait_landed(timeout=60)
        assert abs(sim.position.d - sim.start_position.d) < 0.05 and not sim.armed
    assert BY_NAME["MPC_THR_HOVER"].minimum < derive(airframe)["MPC_THR_HOVER"] < 0.5
