"""The compiled control cascade gives the readable one's motor commands, status and PID terms, to the last bit."""

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from autopilot.control.cascade import NAN, AttitudeSetpoint, FlightController, TrajectorySetpoint
from autopilot.control.fast import FastFlightController
from autopilot.params import Params
from quadsitl.rotations import quat_from_euler
from sitl.airframe import load_airframe
from sitl.vehicle import Plant
from tools.vehicle_params import derive

AIRFRAMES = ("default", "hossain2010", "idrissi2020")


def _pair(airframe):
    made = []
    for cls in (FlightController, FastFlightController):
        params = Params(derive(airframe))
        made.append((cls(params, airframe.rotor_count), params))
    return made


def _outputs(controller, motors) -> bytes:
    """Everything the rest of the autopilot reads from a controller, as exact bytes (−0.0 ≠ 0.0, NaN is NaN)."""
    st = controller.status
    values = [*motors, *st.rotor_thrust, *st.q_sp, *st.rates_sp, *st.torque, st.collective, st.hover_thrust,
              *st.acceleration_sp, *st.velocity_sp, *st.position_sp, controller.mixer.saturated]
    for terms in controller.pid_terms().values():
        values += terms
    return struct.pack(f"<{len(values)}d", *values)


def _setpoints(rng):
    """Every branch of the cascade: position, line following, velocity, NaN axes, yaw hold, feed-forward, limits,
    attitude and body-rate setpoints."""
    far = tuple(rng.uniform(-40, 40, 3).tolist())
    yield TrajectorySetpoint(position=(0.0, 0.0, -5.0))  # hold, yaw held
    yield TrajectorySetpoint(position=far, yaw=0.7, speed_xy=3.0, line_start=(1.0, -2.0))
    yield TrajectorySetpoint(position=far, yaw=-2.5, yaw_rate=0.3, speed_up=1.5, speed_down=0.8)
    yield TrajectorySetpoint(position=(far[0], far[1], NAN), velocity=(NAN, NAN, 0.7))  # land-like
    yield TrajectorySetpoint(velocity=(NAN, NAN, 1.0))  # descend level, xy uncontrolled
    yield TrajectorySetpoint(position=(NAN, NAN, -3.0), velocity=(4.0, -9.0, -1.0), acceleration=(0.5, NAN, 0.2),
                             yaw_rate=-0.4)  # velocity over the limit
    yield TrajectorySetpoint(position=(0.3, 0.1, -1.0), speed_xy=0.0, line_start=(0.3, 0.1))  # short line, no limit
    yield AttitudeSetpoint(q=tuple(quat_from_euler(0.3, -0.2, 1.0).tolist()), thrust=0.6, yaw_rate=0.2)
    yield AttitudeSetpoint(q=(1.0, 0.0, 0.0, 0.0), thrust=0.9, body_rates=(2.0, -1.0, 0.5))
    yield AttitudeSetpoint(q=tuple(quat_from_euler(3.0, 0.1, 0.0).tolist()), thrust=0.05)  # upside down: full saturation


@pytest.mark.parametrize("name", AIRFRAMES)
def test_same_commands_for_random_states_setpoints_resets_and_parameter_changes(name):
    rng = np.random.default_rng(4)
    (ref, ref_params), (fast, fast_params) = _pair(load_airframe(name))
    setpoints = list(_setpoints(rng))
    for step in range(3000):
        est = SimpleNamespace(position=rng.normal(0, 10, 3).tolist(), velocity=rng.normal(0, 3, 3).tolist(),
                              acceleration=rng.normal(0, 2, 3).tolist(), rates=rng.normal(0, 1.5, 3).tolist(),
                              q=quat_from_euler(*rng.normal(0, 0.6, 3)).tolist())
        sp = setpoints[(step // 40) % len(setpoints)]
        dt = 0.004 if step % 500 else 0.0  # the first frame of a flight has no dt
        if step % 333 == 100:
            assert ref.idle() == fast.idle()
        if step % 250 == 125:
            ref.reset()
            fast.reset()
        if step == 1500:
            for params in (ref_params, fast_params):
                params.set("MC_ROLLRATE_P", 0.1)
                params.set("MPC_XY_VEL_I_ACC", 1.5)
                params.set("THR_MDL_FAC", 0.3)
                params.set("IMU_DGYRO_CUTOFF", 50.0)
        if step == 2200:
            for params in (ref_params, fast_params):
                params.set("MPC_USE_HTE", 0)
                params.set("MPC_VEL_I_LIM", 0.0)
        motors = (ref.update(est, sp, dt), fast.update(est, sp, dt))
        assert _outputs(fast, motors[1]) == _outputs(ref, motors[0]), f"step {step}, {sp}"
        assert all(type(a) is type(b) for a, b in zip(motors[0], motors[1]))


def test_same_closed_loop_flight():
    """Each controller flies its own plant through takeoff, a line, a turn and an attitude phase: same flight."""
    airframe = load_airframe("default")
    flights = []
    for (controller, _), in zip(_pair(airframe)):
        plant = Plant(airframe)
        trace = []
        for k in range(4000):  # 16 s
            t = k * 0.004
            if t < 6:
                sp = TrajectorySetpoint(position=(0.0, 0.0, -5.0), speed_up=2.0)
            elif t < 11:
                sp = TrajectorySetpoint(position=(15.0, 8.0, -6.0), yaw=1.0, speed_xy=4.0, line_start=(0.0, 0.0))
            elif t < 14:
                sp = TrajectorySetpoint(position=(NAN, NAN, -6.0), velocity=(2.0, -1.0, NAN), yaw_rate=0.5)
            else:
                sp = AttitudeSetpoint(q=tuple(quat_from_euler(0.1, 0.05, 0.0).tolist()), thrust=0.45)
            x = plant.x
            est = SimpleNamespace(position=x[0:3].tolist(), velocity=x[3:6].tolist(), q=x[6:10].tolist(),
                                  rates=x[10:13].tolist(), acceleration=plant.acceleration_ned.tolist())
            motors = controller.update(est, sp, 0.004 if k else 0.0)
            trace.append(_outputs(controller, motors))
            plant.set_command(np.array(motors))
            plant.step(4)
        flights.append((trace, plant.x.copy()))
    (ref_trace, ref_x), (fast_trace, fast_x) = flights
    assert fast_trace == ref_trace
    assert np.array_equal(fast_x, ref_x)
    assert math.dist(ref_x[0:2], (15.0, 8.0)) > 1.0 and ref_x[2] < -3.0  # it flew: up, along the line, on
