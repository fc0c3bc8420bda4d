"""MAVSDK-Python (v4) flies the simulated vehicle like a PX4 SITL: health, arm, takeoff, goto, mission, RTL, land,
offboard velocity (issue 4). The API link is the one MAVSDK listens on (udpin://0.0.0.0:PORT)."""

import asyncio
import contextlib
import math

import pytest

from tools.simulation import Simulation

mavsdk = pytest.importorskip("mavsdk")  # installed by the test extra; a clear skip if someone runs without it
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

pytestmark = pytest.mark.stack
M_PER_DEG = 111_320.0


def _distance(lat, lon, lat0, lon0):
    return math.hypot((lat - lat0) * M_PER_DEG, (lon - lon0) * M_PER_DEG * math.cos(math.radians(lat0)))


async def _first(generator, predicate, timeout=60.0):
    async def scan():
        async for value in generator:
            if predicate(value):
                return value

    return await asyncio.wait_for(scan(), timeout)


@contextlib.asynccontextmanager
async def _ground_station(api_port):
    """MAVSDK as a ground station on the vehicle's API link: the autopilot it finds there."""
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{api_port}")
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK found no autopilot"
        yield system


async def _fly(api_port):
    log = []
    async with _ground_station(api_port) as system:
        tel, act, mis, off = TelemetryAsync(system), ActionAsync(system), MissionAsync(system), OffboardAsync(system)
        health = await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                              and h.is_armable)
        assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
        await act.set_takeoff_altitude(8.0)
        assert await act.get_takeoff_altitude() == pytest.approx(8.0)
        await act.arm()
        await _first(tel.subscribe_armed(), lambda armed: armed, 10)
        await act.takeoff()
        await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 7.5)
        log.append("takeoff")
        home = await tel.home()
        lat0, lon0 = home.latitude_deg, home.longitude_deg
        target = (lat0 + 20 / M_PER_DEG, lon0)
        await act.goto_location(*target, home.absolute_altitude_m + 8.0, 0.0)
        await _first(tel.subscribe_position(), lambda p: _distance(p.latitude_deg, p.longitude_deg, *target) < 0.7)
        log.append("goto")
        d_lat, d_lon = 15 / M_PER_DEG, 15 / (M_PER_DEG * math.cos(math.radians(lat0)))
        corners = [(0, 0), (d_lat, 0), (d_lat, d_lon), (0, d_lon)]
        items = [MissionItem(latitude_deg=lat0 + a, longitude_deg=lon0 + b, relative_altitude_m=10.0, speed_m_s=5.0,
                             is_fly_through=True, acceptance_radius_m=1.0) for a, b in corners]
        await mis.upload_mission(MissionPlan(items))
        await mis.start_mission()
        progress = await _first(mis.subscribe_mission_progress(), lambda p: p.current == p.total == 4, 120)
        assert await mis.is_mission_finished()
        log.append(f"mission {progress.current}/{progress.total}")
        # offboard: a setpoint first (MAVSDK refuses to start without one), then fly east at 2 m/s
        await off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await off.start()
        await off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
        moving = await _first(tel.subscribe_velocity_ned(), lambda v: abs(v.east_m_s - 2.0) < 0.2, 30)
        assert abs(moving.north_m_s) < 0.5
        await asyncio.sleep(1.0)
        await off.stop()
        log.append("offboard")
        await act.return_to_launch()
        await _first(tel.subscribe_armed(), lambda armed: not armed, 180)
        end = await tel.position()
        assert _distance(end.latitude_deg, end.longitude_deg, lat0, lon0) < 1.5
        log.append("rtl")
    return log


async def _fly_and_watch(sim):
    async def watch():  # keep taking in the plant's truth while MAVSDK flies
        while True:
            sim.pump()
            await asyncio.sleep(0.05)

    watcher = asyncio.create_task(watch())
    try:
        return await _fly(sim.api_port)
    finally:
        watcher.cancel()


def test_mavsdk_flies_the_vehicle():
    with Simulation(lockstep=False, speed=4.0, seed=8) as sim:
        log = asyncio.run(_fly_and_watch(sim))
        assert log == ["takeoff", "goto", "mission 4/4", "offboard", "rtl"]
        # and the vehicle really did it: the truth flew out and came home
        sim.pump()
        assert max(math.hypot(s.n - sim.start_position.n, s.e - sim.start_position.e) for s in sim.truth) > 20.0
        end, start = sim.position, sim.start_position
        assert math.hypot(end.n - start.n, end.e - start.e) < 1.5 and abs(end.d - start.d) < 0.05
