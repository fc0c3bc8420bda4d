"""ArduCopter's parameter names and units over the registry (autopilot/gcs/ardupilot_params.py): conversions both
ways, the action enums, ranges in ArduPilot units, the flavour's own parameters kept beside the parameter file."""

import math

import pytest

from autopilot.gcs.ardupilot_params import MAPPED, ArduPilotParams, mapped_table
from autopilot.params import BY_NAME, ParamError, Params


def test_names_and_units_map_onto_the_registry(tmp_path):
    params = Params()
    view = ArduPilotParams(params, 3, tmp_path / "params-ardupilot.json")
    assert view.get("RTL_ALT") == pytest.approx(params["RTL_RETURN_ALT"] * 100)  # cm
    assert view.set("WPNAV_SPEED", 750) == "MPC_XY_CRUISE" and params["MPC_XY_CRUISE"] == pytest.approx(7.5)
    unit = BY_NAME["MPC_TILTMAX_AIR"].unit
    view.set("ANGLE_MAX", 3000)
    assert params["MPC_TILTMAX_AIR"] == pytest.approx(math.radians(30) if unit == "rad" else 30.0)
    # actions by value: FENCE_ACTION 4 (brake) is our hold (1); RTL (2) reads back as ArduCopter's 1
    view.set("FENCE_ACTION", 4)
    assert params["GF_ACTION"] == 1 and view.get("FENCE_ACTION") == 4
    params.set("GF_ACTION", 2)
    assert view.get("FENCE_ACTION") == 1
    with pytest.raises(ParamError, match=r"WPNAV_SPEED: 5 outside 10\.\.3000 cm/s"):
        view.set("WPNAV_SPEED", 5)
    with pytest.raises(ParamError, match="expected one of 0, 1, 2, 3, 4, 5"):
        view.set("FENCE_ACTION", 7)
    # no ArduCopter name: the registry's own; covered by one: not listed twice
    assert "EST_ATT_KP" in view.index and "MPC_XY_CRUISE" not in view.index and "RTL_ALT" in view.index
    assert view.get("ATC_RAT_RLL_P") == params["MC_ROLLRATE_P"] and "MC_ROLLRATE_P" not in view.index  # by name
    assert [f"SR{n}_EXTRA1" in view.index for n in range(4)] == [True, True, True, False]  # one set per link
    assert view.is_int("FENCE_ENABLE") and view.is_int("SR0_POSITION") and not view.is_int("RTL_ALT")


def test_own_parameters_persist_and_a_changed_registry_drops_entries_quietly(tmp_path, monkeypatch):
    path = tmp_path / "params-ardupilot.json"
    view = ArduPilotParams(Params(), 1, path)
    assert view.set("FENCE_ENABLE", 1) is None and view.set("SR0_EXTRA1", 4) is None
    with pytest.raises(ParamError, match="FENCE_ENABLE: 2 outside 0..1"):
        view.set("FENCE_ENABLE", 2)
    again = ArduPilotParams(Params(), 1, path)
    assert again.get("FENCE_ENABLE") == 1 and again.get("SR0_EXTRA1") == 4 and again.get("ARMING_CHECK") == 1
    # a registry without one of the mapped parameters (another change renamed it): that name is left out
    monkeypatch.setitem(MAPPED, "ATC_RAT_RLL_P", ("NO_SUCH_PARAM", ""))
    assert "ATC_RAT_RLL_P" not in mapped_table() and "ATC_RAT_PIT_P" in mapped_table()
