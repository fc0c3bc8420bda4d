"""The plant's physics step: ESC → motors → rotors → battery → environment → rigid body, integrated with RK4.

`Plant` is what the HIL server, the validation scenarios and the benchmarks use. It holds the state and steps it with
one of two implementations that compute the same equations:

- ``reference`` (this file): readable, one call into each component of sitl/ per stage, numpy.
- ``fast`` (sitl/fast.py): the same equations flattened into one numba-compiled loop, ≈0.3 µs per step.

tests/test_fast_agrees.py holds them to the same trajectories.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsitl.rotations import quat_to_dcm
from sitl import battery as batt
from sitl import body, electrics, rotor
from sitl.airframe import Airframe, Battery
from sitl.environment import LIFTOFF_CLEARANCE_M, MAX_PENETRATION_M, Environment, body_drag, ground_wrench
from sitl.state import CONTACT_SIZE, POS, QUAT, RATE, VEL, Layout

DEFAULT_RATE_HZ = 1000.0
IDEAL_SUPPLY_V = 11.1  # stands in for the battery of airframes that model no electrics (seed 000)


@dataclass(frozen=True)
class PlantModel:
    """Everything the step needs, as arrays, from an airframe and an environment."""

    airframe: Airframe
    environment: Environment
    layout: Layout
    electric: bool
    battery: Battery
    inertia: np.ndarray
    inertia_inv: np.ndarray
    drag: np.ndarray
    rotor_positions: np.ndarray
    spin_axes: np.ndarray
    contacts: np.ndarray

    @classmethod
    def build(cls, airframe: Airframe, environment: Environment = Environment()) -> "PlantModel":
        inertia = np.array(airframe.body.inertia_kg_m2, dtype=float)
        rotor_positions = np.array([r.position_m for r in airframe.rotors], dtype=float)
        contacts = np.vstack([np.array(airframe.ground.contact_points_m, dtype=float), rotor_positions])
        drag = np.array(airframe.body.drag_coefficient_N_s2_m2, dtype=float) if environment.drag else np.zeros(3)
        return cls(
            airframe=airframe,
            environment=environment,
            layout=Layout(airframe.rotor_count),
            electric=airframe.propulsion.input_mode == "electric",
            battery=airframe.battery or batt.ideal_supply(IDEAL_SUPPLY_V),
            inertia=inertia,
            inertia_inv=np.linalg.inv(inertia),
            drag=drag,
            rotor_positions=rotor_positions,
            spin_axes=np.array([r.spin_axis for r in airframe.rotors], dtype=float),
            contacts=contacts,
        )

    def rotor_setpoint(self, command: np.ndarray) -> np.ndarray:
        """Normalised actuator commands (0..1, as HIL_ACTUATOR_CONTROLS carries them) → the step's rotor input.

        electric: ESC duty; speed: Ω = u·Ω_max; thrust: the Ω that gives T = u·T_max.
        """
        u = np.array(command, dtype=float)
        if not all(0.0 <= v <= 1.0 for v in u.tolist()):  # np.clip costs 2 µs a frame; most commands are in range
            u = np.clip(u, 0.0, 1.0)
        prop = self.airframe.propulsion
        if self.electric:
            return u
        if prop.input_mode == "speed":
            return u * prop.max_speed_rad_s
        return np.sqrt(u * prop.max_thrust_N / prop.thrust_factor)

    def thrust_setpoint(self, thrust_N: np.ndarray) -> np.ndarray:
        """Rotor input for thrusts in newtons (the seed 000 'thrust command' mode; speed and thrust modes only)."""
        if self.electric:
            raise ValueError("thrust commands need an airframe with input_mode 'thrust' or 'speed'")
        return np.sqrt(np.maximum(np.asarray(thrust_N, dtype=float), 0.0) / self.airframe.propulsion.thrust_factor)

    def initial_state(self, position_ned=(0.0, 0.0, 0.0), velocity_ned=(0.0, 0.0, 0.0),
                      attitude=(1.0, 0.0, 0.0, 0.0), body_rates=(0.0, 0.0, 0.0),
                      rotor_speeds: np.ndarray | None = None) -> np.ndarray:
        x = np.zeros(self.layout.state_size)
        x[POS], x[VEL], x[RATE] = position_ned, velocity_ned, body_rates
        q = np.asarray(attitude, dtype=float)
        x[QUAT] = q / np.linalg.norm(q)
        if rotor_speeds is not None:
            x[self.layout.rotor_speeds] = rotor_speeds
        return x

    def ground_depth(self, x: np.ndarray) -> float:
        """How far the lowest contact point is below the ground plane (m; negative when clear of it)."""
        dcm = quat_to_dcm(x[QUAT] / np.linalg.norm(x[QUAT]))
        return float(np.max(self.contacts @ dcm[2])) + x[2] - self.environment.ground_down_m

    def resting_state(self, north: float = 0.0, east: float = 0.0, yaw: float = 0.0) -> np.ndarray:
        """Level on the ground plane, gear compressed by its static load."""
        from quadsitl.rotations import quat_from_euler

        g = self.airframe.ground
        deflection = self.airframe.body.mass_kg * self.environment.gravity_m_s2 / (len(g.contact_points_m) * g.stiffness_N_m)
        lowest = max(p[2] for p in g.contact_points_m)
        down = self.environment.ground_down_m - lowest + deflection
        return self.initial_state((north, east, down), attitude=quat_from_euler(0.0, 0.0, yaw))


class ReferenceStepper:
    """The readable implementation: derivative from the components, classic RK4, then the step's constraints.

    A stepper owns the state it steps: x, the rotor input u and the contact record (Plant reads and writes them in
    place), and returns the outputs y at the new state.
    """

    def __init__(self, model: PlantModel, dt: float):
        self.m, self.dt = model, dt
        self.x = np.zeros(model.layout.state_size)
        self.u = np.zeros(model.layout.rotors)
        self.contact = np.zeros(CONTACT_SIZE)
        a = model.airframe
        self.mass = a.body.mass_kg
        self.prop = a.propulsion
        self.motor = a.motor
        self.g = model.environment.gravity_m_s2
        self.rotor_efficiency = np.ones(model.layout.rotors)  # faults scale a rotor's thrust and torque
        self.battery_resistance = model.battery.internal_resistance_ohm

    def set_battery_resistance(self, ohm: float) -> None:
        self.battery_resistance = ohm

    def derivative(self, x: np.ndarray, u: np.ndarray, wind: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, lay, prop = self.m, self.m.layout, self.prop
        position, velocity, q, omega_b = x[POS], x[VEL], x[QUAT], x[RATE]
        omega = x[lay.rotor_speeds]
        dcm = quat_to_dcm(q)

        # battery open-circuit voltage, then ESC → motor electrics on the shared bus
        soc = batt.state_of_charge(m.battery, x[lay.charge])
        v_oc = batt.open_circuit_voltage(m.battery, soc)
        r_b, i_av = self.battery_resistance, m.battery.avionics_current_A
        eff = self.rotor_efficiency
        if m.electric:
            v_bus = electrics.bus_voltage(u, omega, self.motor, v_oc, r_b, i_av)
            current = electrics.armature_current(u, omega, self.motor, v_bus)
            omega_dot = electrics.speed_derivative(current, omega, self.motor, prop.torque_factor * eff,
                                                   prop.rotor_inertia_kg_m2)
            shaft_torque = self.motor.torque_constant_N_m_A * current
            motor_voltage = u * v_bus
            i_batt = i_av + float(u @ current)
        else:  # speed/thrust modes: Ω follows its setpoint through a first-order lag; no motor electrics
            omega_dot = (u - omega) / prop.time_constant_s if prop.time_constant_s > 0 else np.zeros_like(omega)
            v_bus = max(v_oc - r_b * i_av, 0.0)
            current = np.zeros_like(omega)
            motor_voltage = np.zeros_like(omega)
            shaft_torque = rotor.drag_torque(omega, prop.torque_factor) * eff
            i_batt = i_av

        # rotors (a damaged rotor gives `eff` of its thrust and drag torque)
        thrusts = rotor.thrust(omega, prop.thrust_factor) * eff
        force_b, moment_b = rotor.body_wrench(thrusts, rotor.drag_torque(omega, prop.torque_factor) * eff,
                                              m.rotor_positions, m.spin_axes)
        h_rotor = rotor.angular_momentum(omega, prop.rotor_inertia_kg_m2, m.spin_axes)
        h_rotor_dot = rotor.angular_momentum(omega_dot, prop.rotor_inertia_kg_m2, m.spin_axes)

        # environment: drag against the air, ground contact, gravity
        force_b = force_b + body_drag(dcm.T @ (velocity - wind), m.drag)
        force_w = np.zeros(3)
        if m.environment.ground:
            g = m.airframe.ground
            force_w, moment_g = ground_wrench(position, velocity, dcm, omega_b, m.contacts, g.stiffness_N_m,
                                              g.damping_N_s_m, g.friction_coefficient, m.environment.ground_down_m)
            moment_b = moment_b + moment_g

        # rigid body
        gravity = np.array([0.0, 0.0, self.g])
        accel = (dcm @ force_b + force_w) / self.mass + gravity
        omega_b_dot = body.angular_acceleration(m.inertia, m.inertia_inv, omega_b, moment_b, h_rotor, h_rotor_dot)

        xdot = np.concatenate([velocity, accel, body.quaternion_derivative(q, omega_b), omega_b_dot, omega_dot,
                               [i_batt]])
        y = np.concatenate([dcm.T @ (accel - gravity), accel, [v_bus, i_batt, soc], motor_voltage, current,
                            thrusts, shaft_torque])
        return xdot, y

    def advance(self, wind: np.ndarray, n_steps: int, t0: float) -> np.ndarray:
        """Advance x in place by n_steps of RK4 with u and wind held; return the outputs at the final state."""
        dt, x, u, contact = self.dt, self.x, self.u, self.contact
        for k in range(n_steps):
            if not self.m.electric and self.prop.time_constant_s == 0:
                x[self.m.layout.rotor_speeds] = u
            sink_rate = x[5]  # a touchdown is recorded with the speed the step started with
            k1, _ = self.derivative(x, u, wind)
            k2, _ = self.derivative(x + 0.5 * dt * k1, u, wind)
            k3, _ = self.derivative(x + 0.5 * dt * k2, u, wind)
            k4, _ = self.derivative(x + dt * k3, u, wind)
            x += dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            self.constrain(x, contact, t0 + (k + 1) * dt, sink_rate)
        return self.derivative(x, u, wind)[1]

    def constrain(self, x: np.ndarray, contact: np.ndarray, t: float, sink_rate: float) -> None:
        """After a step: unit quaternion, non-negative rotor speeds, ground never passed through, touchdowns."""
        x[QUAT] /= np.linalg.norm(x[QUAT])
        speeds = x[self.m.layout.rotor_speeds]
        np.maximum(speeds, 0.0, out=speeds)
        if not self.m.environment.ground:
            return
        depth = self.m.ground_depth(x)
        if depth > MAX_PENETRATION_M:
            x[2] -= depth - MAX_PENETRATION_M
            x[5] = min(x[5], 0.0)
        if contact[0] == 0.0 and depth > 0.0:  # touchdown
            contact[:] = (1.0, sink_rate, contact[2] + 1, max(contact[3], sink_rate), t)
        elif contact[0] == 1.0 and depth < -LIFTOFF_CLEARANCE_M:  # lift-off
            contact[0] = 0.0


class Plant:
    """A simulated vehicle: state, simulation time and the step, with the reference or the fast implementation."""

    def __init__(self, airframe: Airframe, environment: Environment = Environment(), rate_hz: float = DEFAULT_RATE_HZ,
                 backend: str = "fast"):
        if rate_hz <= 0 or not math.isfinite(rate_hz):
            raise ValueError(f"physics rate must be a positive number of Hz, got {rate_hz}")
        self.model = PlantModel.build(airframe, environment)
        self.dt = 1.0 / rate_hz
        self.backend = backend
        if backend == "fast":
            from sitl.fast import FastStepper

            self._stepper = FastStepper(self.model, self.dt)
        elif backend == "reference":
            self._stepper = ReferenceStepper(self.model, self.dt)
        else:
            raise ValueError(f"backend must be 'fast' or 'reference', got {backend!r}")
        # the stepper's own arrays, changed in place from here on
        self.x, self.contact, self._rotor_input = self._stepper.x, self._stepper.contact, self._stepper.u
        self.reset(self.model.resting_state() if environment.ground else self.model.initial_state())

    @property
    def time_s(self) -> float:
        return self.steps * self.dt

    @property
    def layout(self) -> Layout:
        return self.model.layout

    def reset(self, x: np.ndarray) -> None:
        self.x[:] = x
        self.steps = 0
        self.contact[:] = 0.0
        # starting on the ground is resting there, not a touchdown
        self.contact[0] = 1.0 if self.model.environment.ground and self.model.ground_depth(self.x) > 0 else 0.0
        self.y = self._stepper.advance(np.zeros(3), 0, 0.0)

    def set_command(self, command: np.ndarray) -> None:
        """Normalised actuator commands 0..1 (per rotor, airframe order), held until the next call."""
        self._rotor_input[:] = self.model.rotor_setpoint(command)

    def set_thrust(self, thrust_N: np.ndarray) -> None:
        """Per-rotor thrust in newtons (thrust/speed input modes)."""
        self._rotor_input[:] = self.model.thrust_setpoint(thrust_N)

    def set_rotor_speed(self, omega_rad_s: np.ndarray) -> None:
        """Per-rotor speed in rad/s (thrust/speed input modes; seed 001 commands its motors this way)."""
        if self.model.electric:
            raise ValueError("speed commands need an airframe with input_mode 'thrust' or 'speed'")
        self._rotor_input[:] = np.maximum(np.asarray(omega_rad_s, dtype=float), 0.0)

    def set_duty(self, duty: np.ndarray) -> None:
        """ESC duty 0..1 per rotor (electric mode)."""
        self._rotor_input[:] = np.clip(np.asarray(duty, dtype=float), 0.0, 1.0)

    def fail_rotor(self, index: int, efficiency: float) -> None:
        """From now on rotor `index` (0-based) gives `efficiency` (0..1) of its thrust and torque."""
        self._stepper.rotor_efficiency[index] = efficiency

    def age_battery(self, extra_resistance_ohm: float = 0.0, capacity_loss: float = 0.0) -> None:
        """The pack sags at once: more internal resistance, and a share of its capacity gone."""
        battery = self.model.battery
        self._stepper.set_battery_resistance(self._stepper.battery_resistance + extra_resistance_ohm)
        self.x[self.layout.charge] += capacity_loss * battery.capacity_Ah * 3600.0

    def step(self, n_steps: int = 1, wind_ned: np.ndarray | None = None) -> None:
        """Advance n_steps physics steps with the current command and wind held. x changes in place; y is the
        outputs at the new state (the fast backend rewrites one array: copy it to keep it)."""
        wind = np.zeros(3) if wind_ned is None else np.asarray(wind_ned, dtype=float)
        self.y = self._stepper.advance(wind, n_steps, self.time_s)
        self.steps += n_steps

    def sensing_stepper(self, n_steps: int, sensor_buffer: np.ndarray):
        """For FastSensorSuite.frame_stepper (the fast backend): a function (wind_ned, time_us) → flags that does
        step(n_steps, wind_ned) and then the compiled sensor suite's sample of the new state at time_us into its
        buffer, in one compiled call (sitl.fast.advance_and_sense; its flags: sitl.sensors.fast.sense). Made once,
        called once a frame: what it needs is bound here, not looked up per call."""
        from sitl.fast import advance_and_sense

        buffer, dt = self._stepper.buffer, self.dt

        def step_and_sense(wind_ned: np.ndarray, time_us: int) -> int:
            flags = advance_and_sense(buffer, wind_ned, n_steps, self.steps * dt, sensor_buffer, time_us)
            self.steps += n_steps
            return flags

        return step_and_sense

    # --- readable views of the state and outputs -------------------------------------------------------------
    @property
    def position_ned(self) -> np.ndarray:
        return self.x[POS]

    @property
    def velocity_ned(self) -> np.ndarray:
        return self.x[VEL]

    @property
    def attitude(self) -> np.ndarray:
        return self.x[QUAT]

    @property
    def body_rates(self) -> np.ndarray:
        return self.x[RATE]

    @property
    def rotor_speeds(self) -> np.ndarray:
        return self.x[self.layout.rotor_speeds]

    @property
    def specific_force_body(self) -> np.ndarray:
        return self.y[0:3]

    @property
    def acceleration_ned(self) -> np.ndarray:
        return self.y[3:6]

    @property
    def battery_voltage(self) -> float:
        return float(self.y[6])

    @property
    def battery_current(self) -> float:
        return float(self.y[7])

    @property
    def state_of_charge(self) -> float:
        return float(self.y[8])

    @property
    def charge_drawn_Ah(self) -> float:
        return float(self.x[self.layout.charge]) / 3600.0

    @property
    def motor_voltages(self) -> np.ndarray:
        return self.y[self.layout.motor_voltage()]

    @property
    def motor_currents(self) -> np.ndarray:
        return self.y[self.layout.motor_current()]

    @property
    def rotor_thrusts(self) -> np.ndarray:
        return self.y[self.layout.rotor_thrust()]

    @property
    def rotor_torques(self) -> np.ndarray:
        return self.y[self.layout.rotor_torque()]

    @property
    def on_ground(self) -> bool:
        return bool(self.contact[0])

    @property
    def last_touchdown_speed(self) -> float:
        return float(self.contact[1])

    @property
    def max_touchdown_speed(self) -> float:
        return float(self.contact[3])

