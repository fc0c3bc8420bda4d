"""Earth's magnetic field from the World Magnetic Model (WMM, NOAA and BGS) for a date, through `pygeomag`.

Both processes use it: the plant to make magnetometer readings at home, for the simulation date (`quadsitl plant
--date`, default today UTC), the autopilot to know the declination at its own first GPS fix, for its own UTC date, as
PX4 looks it up in its world magnetic model tables. The model is the full degree-12 WMM with its secular variation:
WMM2025 for 2025–2029, and the earlier 5-year models (WMM2020, WMM2015v2, WMM2010) for dates back to 2010, each used
within its own life span (`pygeomag` picks the coefficient file by year). Accuracy is the model's own: NOAA's test
values are met to 0.01° and 1 nT (tests/test_magfield.py).

A call costs about 0.2 ms (a few ms the first time a model's coefficients load); the plant calls it once per run, at
home, and each (place, date) is cached.
"""

from __future__ import annotations

import datetime as _dt
import math
from functools import lru_cache

import numpy as np

FIRST_DAY, LAST_DAY = _dt.date(2010, 1, 1), _dt.date(2029, 12, 31)  # the span of the WMM coefficient sets shipped


def today_utc() -> _dt.date:
    return _dt.datetime.now(_dt.timezone.utc).date()


def check_date(day: _dt.date) -> _dt.date:
    """The day if a World Magnetic Model covers it, else a ValueError that says which days are covered."""
    if not FIRST_DAY <= day <= LAST_DAY:
        raise ValueError(f"{day.isoformat()}: outside the World Magnetic Model's span ({FIRST_DAY.isoformat()} … "
                         f"{LAST_DAY.isoformat()}, WMM2010 to WMM2025); give a date within it")
    return day


def within_span(day: _dt.date) -> _dt.date:
    """The day, or the nearest one the models cover: an autopilot's tables, fixed when it was built, never fail."""
    return min(max(day, FIRST_DAY), LAST_DAY)


def decimal_year(day: _dt.date) -> float:
    """2026-07-02 → 2026.5: the date as the WMM takes it (the day's start)."""
    start = _dt.date(day.year, 1, 1)
    return day.year + (day - start).days / (_dt.date(day.year + 1, 1, 1) - start).days


@lru_cache(maxsize=None)
def _model(year: int):
    from pygeomag import GeoMag

    return GeoMag(base_year=year)


@lru_cache(maxsize=256)
def _field_nT(lat_deg: float, lon_deg: float, alt_m: float, day: _dt.date) -> tuple[float, float, float]:
    check_date(day)
    result = _model(day.year).calculate(glat=lat_deg, glon=lon_deg, alt=alt_m / 1000.0, time=decimal_year(day))
    return result.x, result.y, result.z


def field_ned_gauss(lat_deg: float, lon_deg: float, alt_m: float = 0.0, day: _dt.date | None = None) -> np.ndarray:
    """The main field (north, east, down) in gauss at a place (geodetic, altitude above sea level) on a day (default
    today UTC)."""
    return np.array(_field_nT(float(lat_deg), float(lon_deg), float(alt_m), day or today_utc())) * 1e-5  # nT → G


def declination_rad(lat_deg: float, lon_deg: float, alt_m: float = 0.0, day: _dt.date | None = None) -> float:
    """Angle from true north to magnetic north, positive east."""
    north, east, _ = _field_nT(float(lat_deg), float(lon_deg), float(alt_m), day or today_utc())
    return math.atan2(east, north)
