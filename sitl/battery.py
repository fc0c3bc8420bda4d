"""LiPo battery: open-circuit voltage from state of charge, internal resistance, charge drawn.

The pack's terminal voltage is V = cells·OCV(SoC) − I·R. Below zero state of charge the open-circuit voltage collapses
over the last 2 % of capacity, so a pack run flat stops driving the motors instead of delivering charge it does not have.
"""

from __future__ import annotations

from quadsitl.compiled import stage

FLAT_MARGIN = 0.02  # fraction of capacity over which the voltage of an empty pack falls to zero


@stage
def state_of_charge(initial_soc: float, capacity_As: float, charge_drawn_As: float) -> float:
    """Remaining charge as a fraction of capacity (may go slightly negative when run flat)."""
    return initial_soc - charge_drawn_As / capacity_As


@stage
def interpolate(x: float, xp, fp) -> float:
    """np.interp for increasing xp: linear between the points, the end values outside them."""
    last = len(xp) - 1
    if x >= xp[last]:
        return fp[last]
    if x <= xp[0]:
        return fp[0]
    j = 1
    while xp[j] < x:
        j += 1
    return fp[j - 1] + (x - xp[j - 1]) * (fp[j] - fp[j - 1]) / (xp[j] - xp[j - 1])


@stage
def open_circuit_voltage(cells: float, soc: float, soc_points, ocv_per_cell_V) -> float:
    """Pack open-circuit voltage (V) at a state of charge, from the per-cell curve."""
    if soc >= 0.0:
        return cells * interpolate(soc, soc_points, ocv_per_cell_V)
    return cells * ocv_per_cell_V[0] * max(0.0, 1.0 + soc / FLAT_MARGIN)


def ideal_supply(voltage_V: float):
    """A stiff, bottomless voltage source (for bench tests of a motor at a fixed voltage)."""
    from sitl.airframe import Battery

    return Battery(1, 1e9, 0.0, (0.0, 1.0), (voltage_V, voltage_V), 1.0, 0.0)
