"""MAVSDK-Python against the ArduPilot flavour (issue 15): it recognises ArduPilot from the HEARTBEAT and drives it
the ArduPilot way (GUIDED, NAV_TAKEOFF with a relative altitude, LAND by mode number): arm, take off, land."""

import asyncio
import math

import pytest

from tools.simulation import Simulation

pytest.importorskip("mavsdk")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from tests.test_gcs_mavsdk import _first, _ground_station  # noqa: E402

pytestmark = pytest.mark.stack


async def _fly(sim):
    log = []
    async with _ground_station(sim.api_port) as system:
        tel, act = TelemetryAsync(system), ActionAsync(system)
        await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok)
        await act.set_takeoff_altitude(6.0)
        await act.arm()
        await _first(tel.subscribe_armed(), lambda armed: armed, 10)
        log.append("armed")
        await act.takeoff()
        await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 5.5)
        mode = await _first(tel.subscribe_flight_mode(), lambda m: True, 5)
        log.append(f"takeoff {mode}")
        await act.land()
        await _first(tel.subscribe_armed(), lambda armed: not armed, 120)
        log.append("landed")
    return log


async def _fly_and_watch(sim):
    async def watch():
        while True:
            sim.pump()
            await asyncio.sleep(0.05)

    watcher = asyncio.create_task(watch())
    try:
        return await _fly(sim)
    finally:
        watcher.cancel()


def test_mavsdk_arms_takes_off_and_lands_the_ardupilot_flavour():
    with Simulation(flavour="ardupilot", instance=44, lockstep=False, speed=4.0, seed=9) as sim:
        log = asyncio.run(_fly_and_watch(sim))
        assert log == ["armed", "takeoff 7", "landed"], log  # 7: MAVSDK's OFFBOARD, its name for ArduCopter's GUIDED
        sim.pump()
        assert max(sim.start_position.d - s.d for s in sim.truth) > 5.5
        end, start = sim.position, sim.start_position
        assert math.hypot(end.n - start.n, end.e - start.e) < 1.5 and abs(end.d - start.d) < 0.1
