"""The control cascade, the mixer, the PID and the estimator's prediction: one implementation each, compiled, whose
source runs as plain Python under NUMBA_DISABLE_JIT=1 (the readable reference) with the same results."""

import json
import math
import subprocess
import sys
import textwrap
from types import SimpleNamespace

import numpy as np
import pytest

from autopilot.control.cascade import NAN, AttitudeSetpoint, FlightController, TrajectorySetpoint
from autopilot.control.mixer import mix, normalized_allocation
from autopilot.control.pid import Pid
from autopilot.estimator.complementary import ComplementaryEstimator
from autopilot.params import Params
from quadsitl.rotations import quat_from_euler, quat_to_euler
from sitl.airframe import load_airframe
from sitl.vehicle import Plant
from tools.vehicle_params import derive


def _fly(airframe, seconds, setpoint_at):
    """The cascade flying the plant on its true state (no estimator) for `seconds`; returns the plant and trace."""
    controller = FlightController(Params(derive(airframe)), airframe.rotor_count)
    plant = Plant(airframe)
    trace = []
    for k in range(int(seconds / 0.004)):
        x = plant.x
        est = SimpleNamespace(position=x[0:3].tolist(), velocity=x[3:6].tolist(), q=x[6:10].tolist(),
                              rates=x[10:13].tolist(), acceleration=plant.acceleration_ned.tolist())
        motors = controller.update(est, setpoint_at(k * 0.004), 0.004 if k else 0.0)
        plant.set_command(np.array(motors))
        plant.step(4)
        trace.append(plant.x.copy())
    return plant, np.array(trace), controller


@pytest.mark.parametrize("name", ["default", "hossain2010", "idrissi2020"])
def test_the_cascade_holds_a_point_and_flies_a_leg_on_every_airframe(name):
    airframe = load_airframe(name)

    def setpoint(t):
        if t < 10:
            return TrajectorySetpoint(position=(0.0, 0.0, -5.0), speed_up=2.0)
        return TrajectorySetpoint(position=(15.0, 8.0, -6.0), yaw=1.0, speed_xy=4.0, line_start=(0.0, 0.0))

    plant, trace, controller = _fly(airframe, 24.0, setpoint)
    hover = trace[int(8 / 0.004):int(10 / 0.004)]
    assert np.abs(hover[:, 2] + 5.0).max() < 0.1 and np.abs(hover[:, 0:2]).max() < 0.1  # held the point
    # the hover thrust it learned: m·g over the rotors' full thrust
    truth = airframe.body.mass_kg * 9.80665 / (airframe.rotor_count * airframe.propulsion.max_thrust_N)
    assert controller.status.hover_thrust == pytest.approx(truth, rel=0.05)
    assert math.dist(plant.x[0:3], (15.0, 8.0, -6.0)) < 0.3  # the end of the leg
    assert quat_to_euler(plant.x[6:10])[2] == pytest.approx(1.0, abs=0.02)  # at the heading asked for
    # along the leg, the vehicle stays near the line from (0, 0) to (15, 8)
    leg = trace[int(10 / 0.004):]
    direction = np.array([15.0, 8.0]) / math.hypot(15.0, 8.0)
    cross = leg[:, 0] * direction[1] - leg[:, 1] * direction[0]
    assert np.abs(cross).max() < 0.5


def test_an_attitude_setpoint_gives_that_attitude():
    airframe = load_airframe("default")
    q = tuple(quat_from_euler(0.1, -0.05, 0.3).tolist())
    plant, _, _ = _fly(airframe, 4.0, lambda t: AttitudeSetpoint(q=q, thrust=0.3))
    assert quat_to_euler(plant.x[6:10]) == pytest.approx([0.1, -0.05, 0.3], abs=0.01)


def test_the_mixer_keeps_roll_and_pitch_first_and_reports_saturation():
    rotors = [(0.18, 0.18, 0.016), (-0.18, -0.18, 0.016), (0.18, -0.18, -0.016), (-0.18, 0.18, -0.016)]
    allocation = normalized_allocation(rotors).T.copy()
    out = np.zeros(4)
    assert not mix(allocation, 0.0, 0.0, 0.0, 0.4, out) and out == pytest.approx([0.4] * 4)
    # a roll demand the collective leaves room for: delivered exactly, ±√2/2 per unit
    assert not mix(allocation, 0.2, 0.0, 0.0, 0.4, out)
    assert out - 0.4 == pytest.approx(np.array([-1, 1, 1, -1]) * 0.2 * math.sqrt(0.5))
    # roll and yaw beyond the headroom: the roll is kept, the yaw cut, and the mixer says so
    assert mix(allocation, 0.5, 0.0, 1.0, 0.5, out)
    roll = (out[1] + out[2] - out[0] - out[3]) / 2
    assert roll == pytest.approx(2 * 0.5 * math.sqrt(0.5), rel=1e-9) and out.min() >= 0 and out.max() <= 1


def test_pid_integral_holds_when_saturated_and_the_derivative_ignores_setpoint_steps():
    pid = Pid(2.0, 1.0, 0.5, output_limits=(-1.0, 1.0), integral_limit=0.5)
    for _ in range(100):
        assert pid.update(10.0, 0.0, 0.01) == 1.0  # saturated: pushing further does not wind up
    assert pid.integral == 0.0
    pid.reset()
    pid.update(0.0, 0.0, 0.01)
    pid.update(1.0, 0.0, 0.01)  # a setpoint step, the measurement still: no derivative kick
    assert pid.terms[2] == 0.0
    for _ in range(2000):
        pid.update(0.1, 0.0, 0.01)
    assert pid.integral == 0.5  # clamped at its limit


def test_the_prediction_levels_a_tilted_attitude_toward_the_accelerometer():
    est = ComplementaryEstimator(Params())
    est.q = quat_from_euler(0.2, 0.0, 0.0)
    est.aligned_at = 0
    for k in range(1, 2500):  # 10 s of a level, still IMU
        est._propagate(k * 4000, 0.004, 0.0, 0.0, -9.80665, 0.0, 0.0, 0.0)
    assert abs(quat_to_euler(np.array(est.q))[0]) < 0.025  # from 0.2 rad (kp 0.3/s, the bias learning with it)


def test_the_same_source_runs_as_plain_python_with_the_same_results():
    code = textwrap.dedent("""
        import json, math, sys
        from types import SimpleNamespace
        from autopilot.control import cascade, mixer, pid
        from autopilot.estimator import complementary
        from autopilot.control.cascade import FlightController, TrajectorySetpoint, AttitudeSetpoint
        from autopilot.params import Params
        # the kernels are compiled (unless NUMBA_DISABLE_JIT); their stage functions are plain Python from Python
        compiled = [hasattr(f, "py_func") for f in (cascade.cascade_update, complementary.predict, mixer.mix,
                                                    pid.pid_update, cascade.thrust_to_attitude)]
        controller = FlightController(Params(), 4)
        est = complementary.ComplementaryEstimator(Params())
        est.aligned_at = 0
        out = []
        for k in range(1, 200):
            t = k * 0.004
            est._propagate(k * 4000, 0.004, 0.3 * math.sin(t), -0.2, -9.6, 0.02, -0.01 * t, 0.05)
            e = est.estimate
            state = SimpleNamespace(position=[1.0 * t, 0.0, -t], velocity=[0.5, -0.2, 0.1], q=e.q, rates=e.rates,
                                    acceleration=e.acceleration)
            sp = (TrajectorySetpoint(position=(10.0, 3.0, -5.0), line_start=(0.0, 0.0)) if k < 150 else
                  AttitudeSetpoint(q=(0.99, 0.1, 0.0, 0.0), thrust=0.5))
            out.append(controller.update(state, sp, 0.004) + e.q + e.position)
        print(json.dumps({"compiled": compiled, "out": out}))
    """)
    runs = {}
    for jit in ("0", "1"):
        env = {"NUMBA_DISABLE_JIT": jit, "PATH": "/usr/bin:/bin"}
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
        assert done.returncode == 0, done.stderr
        runs[jit] = json.loads(done.stdout)
    assert runs["0"]["compiled"] == [True, True, False, False, False] and runs["1"]["compiled"] == [False] * 5
    assert np.array(runs["1"]["out"]) == pytest.approx(np.array(runs["0"]["out"]), rel=1e-9, abs=1e-12)
