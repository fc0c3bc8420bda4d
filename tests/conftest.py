"""Shared fixtures, and the test tiers: a test that starts the real plant and autopilot processes is marked `stack`
(those taking the `sim` or `sim_factory` fixtures are marked here), so `pytest -m "not stack"` is the fast inner loop;
an unmarked test that starts the processes anyway fails, naming the marker it needs."""

import numpy as np
import pytest

from sitl.airframe import load_airframe

pytest_plugins = ["tools.pytest_plugin"]  # the `sim` fixture (docs/mission-tests.md)
STACK_FIXTURES = {"sim", "sim_factory"}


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
