"""A PID with output limits, anti-windup, derivative on measurement through a low-pass filter, and reset.

One implementation, two stage functions (quadsitl.compiled): `pid_update` and `pid_reset` work on row k of a gains
array and a state array (the cascade keeps all its PIDs in one of each) and are compiled into the cascade's kernel;
called from Python, and under NUMBA_DISABLE_JIT=1, they are the same source run as plain Python. `Pid` is the same for
a Python caller that wants one PID object (the seed-000 controller).

Time is passed in (dt in seconds of simulation time), never read from a clock.
"""

from __future__ import annotations

import math

import numpy as np

from quadsitl.compiled import stage

# a row of the gains array
KP, KI, KD, OUT_LO, OUT_HI, I_LIMIT, D_CUTOFF_HZ, I_WITHIN, N_GAINS = range(9)
# a row of the state array: the integral (output units), the filtered derivative of the measurement, the last
# measurement (and whether there is one), the last P, I and D terms (for the logs)
INTEGRAL, DERIVATIVE, LAST, HAS_LAST, P_TERM, I_TERM, D_TERM, N_STATE = range(8)


def gains_row(kp: float, ki: float = 0.0, kd: float = 0.0, output_limits=(-math.inf, math.inf),
              integral_limit: float = math.inf, d_cutoff_hz: float = 0.0, integrate_within: float = math.inf):
    """The gains of one PID as a row (d_cutoff_hz 0: no filter)."""
    return [kp, ki, kd, output_limits[0], output_limits[1], integral_limit, d_cutoff_hz, integrate_within]


@stage
def pid_update(gains, state, k, setpoint, measurement, dt, feedforward, hold_integral, measurement_rate):
    """u = ff + kp·e + ki·∫e − kd·ḿ (filtered), clamped to [lo, hi]; e = setpoint − measurement.

    The derivative acts on the measurement (setpoint steps do not kick), differentiated unless `measurement_rate` is
    given (not NaN, e.g. a gyro), through a first-order low-pass (exact discretisation 1 − e^(−2π·f·dt)). The
    integral is clamped to ±I_LIMIT (output units) and stops while the output is saturated in the direction the error
    pushes, while |e| ≥ I_WITHIN, and while `hold_integral` (the actuators could not deliver: don't wind up).
    """
    g, s = gains[k], state[k]
    error = setpoint - measurement
    if not math.isnan(measurement_rate):
        rate = measurement_rate
    elif s[HAS_LAST] == 0.0 or dt <= 0.0:
        rate = 0.0
    else:
        rate = (measurement - s[LAST]) / dt
    s[LAST], s[HAS_LAST] = measurement, 1.0
    if g[D_CUTOFF_HZ] > 0.0 and dt > 0.0:
        s[DERIVATIVE] += (1.0 - math.exp(-2.0 * math.pi * g[D_CUTOFF_HZ] * dt)) * (rate - s[DERIVATIVE])
    else:
        s[DERIVATIVE] = rate
    p_term = g[KP] * error
    d_term = -g[KD] * s[DERIVATIVE]
    integral = s[INTEGRAL]
    unsaturated = feedforward + p_term + integral + d_term
    lo, hi = g[OUT_LO], g[OUT_HI]
    pushing = (unsaturated >= hi and error > 0.0) or (unsaturated <= lo and error < 0.0)
    if dt > 0.0 and g[KI] != 0.0 and not hold_integral and not pushing and abs(error) < g[I_WITHIN]:
        integral = min(g[I_LIMIT], max(-g[I_LIMIT], integral + g[KI] * error * dt))
        s[INTEGRAL] = integral
    s[P_TERM], s[I_TERM], s[D_TERM] = p_term, integral, d_term
    return min(hi, max(lo, feedforward + p_term + integral + d_term))


@stage
def pid_reset(gains, state, k, integral):
    """Forget the history (on mode changes); preload the integral (clamped); the last terms stay for the logs."""
    limit = gains[k, I_LIMIT]
    state[k, INTEGRAL] = min(limit, max(-limit, integral))
    state[k, DERIVATIVE] = 0.0
    state[k, HAS_LAST] = 0.0


class Pid:
    """One PID for Python callers: its gains and state as one-row arrays, updated by pid_update."""

    def __init__(self, kp: float, ki: float = 0.0, kd: float = 0.0, *,
                 output_limits: tuple[float, float] = (-math.inf, math.inf), integral_limit: float = math.inf,
                 d_cutoff_hz: float | None = None, integrate_within: float = math.inf):
        self.gains = np.array([gains_row(kp, ki, kd, output_limits, integral_limit, d_cutoff_hz or 0.0,
                                         integrate_within)])
        self.state = np.zeros((1, N_STATE))

    def update(self, setpoint: float, measurement: float, dt: float, feedforward: float = 0.0,
               measurement_rate: float | None = None, hold_integral: bool = False) -> float:
        return float(pid_update(self.gains, self.state, 0, setpoint, measurement, dt, feedforward, hold_integral,
                                math.nan if measurement_rate is None else measurement_rate))

    def reset(self, integral: float = 0.0) -> None:
        pid_reset(self.gains, self.state, 0, integral)

    @property
    def integral(self) -> float:
        return float(self.state[0, INTEGRAL])

    @property
    def terms(self) -> tuple[float, float, float]:
        """The last (P, I, D) terms."""
        return tuple(self.state[0, P_TERM:D_TERM + 1].tolist())
