"""What an estimator gives the rest of the autopilot, and the small interface every estimator implements."""

from __future__ import annotations

from dataclasses import dataclass, field

from quadsitl.atmosphere import STANDARD_GRAVITY
from quadsitl.geodesy import GeoPoint, LocalFrame


@dataclass
class Estimate:
    """The vehicle's state as the autopilot believes it: local NED around `origin`, SI units, FRD body axes."""

    time_us: int = 0
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    acceleration: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # kinematic, NED
    q: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    rates: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # bias-corrected body rates
    specific_force: list[float] = field(default_factory=lambda: [0.0, 0.0, -STANDARD_GRAVITY])
    origin: GeoPoint | None = None
    frame: LocalFrame | None = None
    # health, as the pre-arm checks and SYS_STATUS read it
    imu_ok: bool = False
    attitude_ok: bool = False
    baro_ok: bool = False
    mag_ok: bool = False
    gps_ok: bool = False
    position_ok: bool = False
    gps_fix: int = 0
    gps_satellites: int = 0
    gps_eph_m: float = 99.0
    gps_epv_m: float = 99.0
    gps_lat_lon_alt: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pressure_Pa: float = 0.0
    temperature_C: float = 15.0
    baro_alt_m: float = 0.0

    def geodetic(self) -> tuple[float, float, float]:
        """(lat°, lon°, alt m MSL) of the estimated position; zeros before the origin is known."""
        if self.frame is None:
            return 0.0, 0.0, 0.0
        return self.frame.to_geodetic(self.position)


class Estimator:
    """Plug-in point. Subclasses fold each HIL message into `estimate`."""

    name = "base"

    def __init__(self) -> None:
        self.estimate = Estimate()

    def on_sensor(self, msg) -> None:
        """HIL_SENSOR (time_usec is the autopilot's clock)."""

    def on_gps(self, msg, now_us: int) -> None:
        """HIL_GPS."""

    def on_truth(self, msg) -> None:
        """HIL_STATE_QUATERNION."""

    def wants_truth(self) -> bool:
        return False
