"""Shared fixtures, and the test tiers: a test that starts the real plant and autopilot processes is marked `stack`
(those taking the `sim` or `sim_factory` fixtures are marked here), so `pytest -m "not stack"` is the fast inner loop;
an unmarked test that starts the processes anyway fails, naming the marker it needs.

`--hogs N` runs the session beside N processes that each want a whole core, at normal priority (a laptop busy with
QGroundControl, a browser and an IDE): `python -m pytest -m stack --hogs 2` is the stack tier on a loaded machine."""

import subprocess
import sys

import numpy as np
import pytest

from sitl.airframe import load_airframe

pytest_plugins = ["tools.pytest_plugin"]  # the `sim` fixture (docs/mission-tests.md)
STACK_FIXTURES = {"sim", "sim_factory"}


def pytest_addoption(parser):
    parser.addoption("--hogs", type=int, default=0, metavar="N",
                     help="run the tests beside N CPU hogs (busy loops at normal priority)")


@pytest.fixture(scope="session", autouse=True)
def _cpu_hogs(request):
    count = request.config.getoption("--hogs")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    yield
    for hog in hogs:
        hog.kill()
        hog.wait()


def pytest_collection_modifyitems(config, items):
    for item in items:
        if STACK_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.stack)


@pytest.fixture(autouse=True)
def _fast_tier_starts_no_vehicle(request, monkeypatch):
    """In a test not marked `stack`, starting the plant and autopilot is an error (it belongs in the stack tier)."""
    if request.node.get_closest_marker("stack") is not None:
        return
    from tools.launch import VehicleProcesses

    def refuse(self):
        raise AssertionError(f"{request.node.nodeid} starts the plant and autopilot: mark it @pytest.mark.stack")

    monkeypatch.setattr(VehicleProcesses, "start", refuse)


@pytest.fixture(scope="session")
def default_airframe():
    return load_airframe("default")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
