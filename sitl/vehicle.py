"""The simulated vehicle: an airframe's model as arrays, its state, simulation time, and the step (sitl/step.py).

`Plant` is what the HIL server, the validation scenarios and the benchmarks use. It owns one float buffer with the
model's constants and everything that changes (sitl.step.plant_views); x, y, u and the contact record are views into
it, read and written in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadsitl.rotations import rotation_matrix
from sitl import battery as batt
from sitl import body, environment, step
from sitl.airframe import Airframe, Battery
from sitl.environment import Environment
from sitl.state import POS, QUAT, RATE, VEL, Layout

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
        q = x[QUAT] / np.linalg.norm(x[QUAT])
        return environment.ground_depth(float(x[2]), rotation_matrix(*q.tolist()), self.contacts.ravel(),
                                        self.environment.ground_down_m)

    def resting_state(self, north: float = 0.0, east: float = 0.0, yaw: float = 0.0) -> np.ndarray:
        """Level on the ground plane, gear compressed by its static load."""
        from quadsitl.rotations import quat_from_euler

        g = self.airframe.ground
        deflection = self.airframe.body.mass_kg * self.environment.gravity_m_s2 / (len(g.contact_points_m) * g.stiffness_N_m)
        lowest = max(p[2] for p in g.contact_points_m)
        down = self.environment.ground_down_m - lowest + deflection
        return self.initial_state((north, east, down), attitude=quat_from_euler(0.0, 0.0, yaw))

    def constants(self) -> np.ndarray:
        """The step's constants, flat, in sitl.step.Constants' order."""
        a, env, bat = self.airframe, self.environment, self.battery
        prop, motor, ground = a.propulsion, a.motor, a.ground
        motor_values = ((motor.resistance_ohm, motor.back_emf_V_s_rad, motor.torque_constant_N_m_A,
                         motor.viscous_friction_N_m_s_rad) if motor is not None else (0.0, 0.0, 0.0, 0.0))
        p = np.array([
            a.body.mass_kg, env.gravity_m_s2, *self.drag, *self.inertia.ravel(), *self.inertia_inv.ravel(),
            prop.thrust_factor, prop.torque_factor, prop.rotor_inertia_kg_m2, prop.time_constant_s,
            *motor_values,
            bat.cells, bat.capacity_Ah * 3600.0, bat.internal_resistance_ohm, bat.initial_soc, bat.avionics_current_A,
            float(self.electric), float(env.ground), env.ground_down_m, ground.stiffness_N_m, ground.damping_N_s_m,
            ground.friction_coefficient, float(np.linalg.norm(self.contacts, axis=1).max())], dtype=float)
        assert len(p) == step.N_CONSTANTS
        return p

    def buffer(self, dt: float) -> np.ndarray:
        """The plant's one array (sitl.step.plant_views): counts and dt, the constants, the geometry and battery
        curve, then zeros for what changes."""
        n, bat = self.layout.rotors, self.battery
        parts = [np.array([n, len(self.contacts), len(bat.soc_points), dt], dtype=float), self.constants(),
                 self.rotor_positions.ravel(), self.spin_axes.ravel(), np.ones(n), self.contacts.ravel(),
                 np.array(bat.soc_points, dtype=float), np.array(bat.ocv_per_cell_V, dtype=float),
                 np.zeros(step.state_sizes(n)[2])]
        return np.concatenate(parts)


class Plant:
    """A simulated vehicle: state, simulation time and the step."""

    def __init__(self, airframe: Airframe, environment: Environment = Environment(), rate_hz: float = DEFAULT_RATE_HZ):
        if rate_hz <= 0 or not math.isfinite(rate_hz):
            raise ValueError(f"physics rate must be a positive number of Hz, got {rate_hz}")
        self.model = PlantModel.build(airframe, environment)
        self.dt = 1.0 / rate_hz
        self.buffer = self.model.buffer(self.dt)
        self._bind_views()
        self.steps = 0
        self.reset(self.model.resting_state() if environment.ground else self.model.initial_state())

    _VIEWS = ("_constants", "_rotor_efficiency", "x", "_rotor_input", "contact", "y")

    def _bind_views(self) -> None:
        """Views into the buffer, changed in place from here on (faults scale a rotor's thrust and torque)."""
        (_, self._constants, _, _, self._rotor_efficiency, _, _, _, self.x, self._rotor_input, self.contact, self.y,
         _) = step.plant_views(self.buffer)

    def __getstate__(self) -> dict:  # a copy (copy.deepcopy, pickle) has views into its own buffer
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind_views()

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
        self.step(0)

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
        self._rotor_efficiency[index] = efficiency

    def age_battery(self, extra_resistance_ohm: float = 0.0, capacity_loss: float = 0.0) -> None:
        """The pack sags at once: more internal resistance, and a share of its capacity gone."""
        self._constants[step.R_BATT] += extra_resistance_ohm
        self.x[self.layout.charge] += capacity_loss * self.model.battery.capacity_Ah * 3600.0

    def step(self, n_steps: int = 1, wind_ned: np.ndarray | None = None) -> None:
        """Advance n_steps physics steps with the current command and wind held. x changes in place; so does y, the
        outputs at the new state (copy them to keep them)."""
        wind = _STILL_AIR if wind_ned is None else np.asarray(wind_ned, dtype=float)
        step.frame(self.buffer, wind, n_steps, self.steps * self.dt, _NO_SENSORS, 0)
        self.steps += n_steps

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


_STILL_AIR = np.zeros(3)
_NO_SENSORS = np.zeros(0)  # step.frame without the sensor suite
