"""International Standard Atmosphere (ISO 2533), troposphere: pressure, temperature and density from altitude."""

from __future__ import annotations

SEA_LEVEL_PRESSURE_PA = 101325.0
SEA_LEVEL_TEMPERATURE_K = 288.15
LAPSE_RATE_K_M = 0.0065
GAS_CONSTANT_J_KG_K = 287.05287
STANDARD_GRAVITY = 9.80665
_EXPONENT = STANDARD_GRAVITY / (GAS_CONSTANT_J_KG_K * LAPSE_RATE_K_M)  # ≈ 5.2559


def temperature_K(alt_m: float) -> float:
    """Air temperature at altitude (m above MSL, below 11 km)."""
    return SEA_LEVEL_TEMPERATURE_K - LAPSE_RATE_K_M * alt_m


def pressure_Pa(alt_m: float) -> float:
    """Static pressure at altitude (m above MSL, below 11 km)."""
    return SEA_LEVEL_PRESSURE_PA * (temperature_K(alt_m) / SEA_LEVEL_TEMPERATURE_K) ** _EXPONENT


def density_kg_m3(alt_m: float) -> float:
    return pressure_Pa(alt_m) / (GAS_CONSTANT_J_KG_K * temperature_K(alt_m))


def altitude_from_pressure_m(p_Pa: float) -> float:
    """Inverse of pressure_Pa: the barometric altitude the autopilot computes."""
    return (SEA_LEVEL_TEMPERATURE_K / LAPSE_RATE_K_M) * (1 - (p_Pa / SEA_LEVEL_PRESSURE_PA) ** (1 / _EXPONENT))
