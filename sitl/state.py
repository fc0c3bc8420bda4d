"""The plant's state vector and output vector layouts (sitl/step.py computes them; Plant and the recorders read them).

State x (SI):  [0:3] position NED m · [3:6] velocity NED m/s · [6:10] attitude quaternion (w,x,y,z) FRD→NED ·
[10:13] body rates FRD rad/s · [13:13+n] rotor speeds rad/s (≥ 0) · [13+n] charge drawn from the battery A·s.

Outputs y, evaluated at the state: [0:3] specific force FRD m/s² (what an accelerometer measures) · [3:6] acceleration
NED m/s² · [6] bus voltage V · [7] battery current A · [8] battery state of charge · then n each of motor voltage V,
motor current A, rotor thrust N, rotor torque N·m (the motor's shaft torque; the aerodynamic torque in speed modes).

Contact record c: [0] in contact (0/1; set at touchdown, cleared once the lowest point is 5 mm clear) · [1] vertical speed at the last touchdown m/s · [2] touchdowns ·
[3] largest touchdown speed m/s · [4] sim time of the last touchdown s.
"""

from __future__ import annotations

from dataclasses import dataclass

POS, VEL, QUAT, RATE = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)
ROTOR0 = 13
OUTPUT_ROTOR0 = 9  # the first per-rotor output
CONTACT_SIZE = 5


@dataclass(frozen=True)
class Layout:
    rotors: int

    @property
    def rotor_speeds(self) -> slice:
        return slice(ROTOR0, ROTOR0 + self.rotors)

    @property
    def charge(self) -> int:
        return ROTOR0 + self.rotors

    @property
    def state_size(self) -> int:
        return ROTOR0 + self.rotors + 1

    @property
    def output_size(self) -> int:
        return OUTPUT_ROTOR0 + 4 * self.rotors

    def motor_voltage(self) -> slice:
        return slice(OUTPUT_ROTOR0, OUTPUT_ROTOR0 + self.rotors)

    def motor_current(self) -> slice:
        return slice(OUTPUT_ROTOR0 + self.rotors, OUTPUT_ROTOR0 + 2 * self.rotors)

    def rotor_thrust(self) -> slice:
        return slice(OUTPUT_ROTOR0 + 2 * self.rotors, OUTPUT_ROTOR0 + 3 * self.rotors)

    def rotor_torque(self) -> slice:
        return slice(OUTPUT_ROTOR0 + 3 * self.rotors, OUTPUT_ROTOR0 + 4 * self.rotors)
