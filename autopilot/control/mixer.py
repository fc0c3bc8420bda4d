"""Control allocation from the rotor geometry parameters, as PX4's control allocator does it for multirotors.

Rotor i (CA_ROTORi_PX/PY, moment ratio KM, thrust along −z) has the effectiveness (PX4 ActuatorEffectivenessRotors,
thrust coefficient 1): roll −y_i, pitch x_i, yaw KM_i, thrust 1. Its pseudo-inverse is normalized as PX4's
ControlAllocationPseudoInverse normalizes it: roll and pitch columns by √(max(|roll|², |pitch|²) ÷ (n/2)), yaw by its
largest entry, thrust by the mean entry. So a normalized torque of 1 asks for about full differential thrust, whatever
the vehicle's size, and the rate gains (MC_*RATE_*) are on PX4's scale.

Saturation keeps roll/pitch authority first: roll/pitch are scaled to fit, the collective moves to make room, and yaw
gets what headroom is left. Rotor thrust fractions become motor commands through the thrust curve
t = (1−f)·u + f·u² (PX4's THR_MDL_FAC).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.params import Params


def rotor_geometry(params: Params, count: int | None = None) -> list[tuple[float, float, float]]:
    """(x, y, KM) of each rotor from CA_ROTORn_PX/PY/KM (the first CA_ROTOR_COUNT, or `count`)."""
    n = int(params["CA_ROTOR_COUNT"]) if count is None else count
    return [(params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"], params[f"CA_ROTOR{i}_KM"]) for i in range(n)]


def effectiveness(rotors: list[tuple[float, float, float]]) -> np.ndarray:
    """Roll, pitch, yaw torque and collective thrust per unit thrust of each rotor (4 × n), PX4's matrix with CT = 1."""
    return np.array([[-y for _, y, _ in rotors], [x for x, _, _ in rotors], [km for _, _, km in rotors],
                     [1.0] * len(rotors)])


def normalized_allocation(rotors: list[tuple[float, float, float]]) -> np.ndarray:
    """The pseudo-inverse of the effectiveness (n × 4: roll, pitch, yaw, thrust), normalized as PX4 normalizes it."""
    mix = np.linalg.pinv(effectiveness(rotors))
    n = len(rotors)
    roll_pitch = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
    if roll_pitch > 1e-9:
        mix[:, 0:2] /= roll_pitch
    yaw = float(mix[:, 2].max())
    if yaw > 1e-9:
        mix[:, 2] /= yaw
    thrust = float(np.abs(mix[:, 3])[np.abs(mix[:, 3]) > 1e-12].mean())
    mix[:, 3] /= thrust
    mix[np.abs(mix) < 1e-3] = 0.0  # as PX4: no tiny entries
    return mix


class Mixer:
    def __init__(self, rotors: list[tuple[float, float, float]], thrust_model_factor: float):
        self.n = len(rotors)
        self.configure(rotors)
        self.thrust_model_factor = thrust_model_factor
        self.saturated = False

    def configure(self, rotors: list[tuple[float, float, float]]) -> None:
        """Take a new geometry (same rotor count)."""
        mix = normalized_allocation(rotors)
        self._roll, self._pitch, self._yaw, self._thrust = (mix[:, j].tolist() for j in range(4))

    def mix(self, torque: tuple[float, float, float], collective: float) -> list[float]:
        """Thrust fraction (0..1 of full thrust) per rotor for normalized torques (FRD) and a collective 0..1."""
        rp = [torque[0] * a + torque[1] * b for a, b in zip(self._roll, self._pitch)]
        base = [collective * c for c in self._thrust]
        spread = max(rp) - min(rp)
        self.saturated = False
        if spread > 1.0:  # roll/pitch alone exceed the actuators: scale them, keep the direction
            rp = [v / spread for v in rp]
            self.saturated = True
        u = [b + r for b, r in zip(base, rp)]
        high, low = max(u), min(u)
        if high > 1.0:
            u = [v - (high - 1.0) for v in u]
            self.saturated = True
        elif low < 0.0:
            u = [v - low for v in u]
            self.saturated = True
        yaw = [torque[2] * c for c in self._yaw]
        scale = 1.0
        for v, y in zip(u, yaw):
            if y > 0 and v + y > 1.0:
                scale = min(scale, max(0.0, (1.0 - v) / y))
            elif y < 0 and v + y < 0.0:
                scale = min(scale, max(0.0, -v / y))
        if scale < 1.0:
            self.saturated = True
        return [min(1.0, max(0.0, v + scale * y)) for v, y in zip(u, yaw)]

    def commands(self, fractions: list[float], idle: float) -> list[float]:
        """Motor commands 0..1 for thrust fractions, through the thrust curve, never below idle."""
        f = self.thrust_model_factor
        out = []
        for t in fractions:
            if f <= 1e-6:
                u = t
            else:
                u = (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * t)) / (2 * f)
            out.append(min(1.0, max(idle, u)))
        return out
