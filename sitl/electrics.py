"""ESC and DC motor electrics (seed 002 §7–8), and the battery bus that ties them together.

Motor k sees the average voltage d_k·V_bus from its ESC (duty d_k in [0, 1]). Inductance is neglected (seed 002 §7), so
the armature current is algebraic, i_k = (d_k·V_bus − Ke·Ω_k)/R, and the rotor's speed follows seed 002 eq. 8.5,

    d_k·V_bus = (J·R/Kq)·Ω̇ + Ke·Ω + (R·d/Kq)·Ω² (+ (R·c/Kq)·Ω, viscous friction),

i.e. J·Ω̇ = Kq·i − d·Ω² − c·Ω. The ESC is an ideal synchronous buck converter ("damped light"): it draws d_k·i_k from
the bus and lets current flow back when back-EMF exceeds the applied voltage. The bus voltage itself depends on the
current drawn through the pack resistance, V_bus = V_oc − R_b·(I_av + Σ d_k·i_k), which is linear in V_bus and solved
in closed form.

Airframes without motor electrics (input_mode "speed" or "thrust") command the rotor speed, which follows its
setpoint through a first-order lag (a speed-controlled ESC).
"""

from __future__ import annotations

import math

from quadsitl.compiled import stage


@stage
def bus_voltage(v_oc: float, r_batt: float, i_avionics: float, r_motor: float, k_e: float, sum_duty_omega: float,
                sum_duty_squared: float) -> float:
    """Battery terminal voltage (V) with every ESC drawing its share (Σ d·Ω rad/s, Σ d² over the motors); ≥ 0."""
    g = r_batt / r_motor
    v = (v_oc - r_batt * i_avionics + g * k_e * sum_duty_omega) / (1.0 + g * sum_duty_squared)
    return max(v, 0.0)


@stage
def supply_voltage(v_oc: float, r_batt: float, i_avionics: float) -> float:
    """Terminal voltage (V) when only the avionics draw from the pack (no motor electrics modelled); ≥ 0."""
    return max(v_oc - r_batt * i_avionics, 0.0)


@stage
def armature_current(duty: float, v_bus: float, k_e: float, omega: float, r_motor: float) -> float:
    """Motor current (A) for the ESC voltage d·V_bus against the back-EMF Ke·Ω."""
    return (duty * v_bus - k_e * omega) / r_motor


@stage
def speed_derivative(shaft_torque: float, drag_torque: float, c_viscous: float, omega: float, j_rotor: float) -> float:
    """Ω̇ (rad/s²) from J·Ω̇ = Kq·i − d·Ω² − c·Ω: shaft torque against the rotor's drag and the bearings' friction."""
    return (shaft_torque - drag_torque - c_viscous * omega) / j_rotor


@stage
def speed_lag(setpoint: float, omega: float, tau: float) -> float:
    """Ω̇ (rad/s²) of a speed-controlled rotor: Ω follows its setpoint with time constant τ (s; 0: at once)."""
    if tau > 0.0:
        return (setpoint - omega) / tau
    return 0.0


def steady_state_speed(voltage: float, motor, torque_factor: float) -> float:
    """Ω (rad/s) at which Ke·Ω + (R/Kq)·(d·Ω² + c·Ω) = V: seed 002 eq. 8.5 with Ω̇ = 0 (plus viscous friction)."""
    a = motor.resistance_ohm * torque_factor / motor.torque_constant_N_m_A
    b = motor.back_emf_V_s_rad + motor.resistance_ohm * motor.viscous_friction_N_m_s_rad / motor.torque_constant_N_m_A
    return (-b + math.sqrt(b * b + 4 * a * voltage)) / (2 * a)
