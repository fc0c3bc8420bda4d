"""MAVLink 2 signing on the ground links (issue 16): with pymavlink's signing, and with MAVProxy's `signing setup` /
`signing key` flow."""

import hashlib
import os
import shutil
import socket
import stat
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.gcs.signing import key_from_text
from quadsitl.mavlink import codec
from tools.launch import free_udp_port
from tools.simulation import Simulation
from tools.simulation.ground import GCS_COMPID, GCS_SYSID

pytestmark = pytest.mark.stack
PASSPHRASE = "correct horse battery staple"


def test_signing_keys_from_passphrase_hex_and_file(tmp_path):
    key = hashlib.sha256(PASSPHRASE.encode()).digest()  # what MAVProxy's `signing setup PASSPHRASE` sends
    assert key_from_text(PASSPHRASE) == key
    assert key_from_text(key.hex()) == key
    (tmp_path / "k").write_text(key.hex() + "\n")
    assert key_from_text(f"@{tmp_path / 'k'}") == key


class _Stranger:
    """A second ground station on its own socket, signing with `key` (None: unsigned)."""

    def __init__(self, key: bytes | None, sysid: int = GCS_SYSID, compid: int = GCS_COMPID):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = codec(sysid, compid)
        if key is not None:
            self.mav.signing.secret_key, self.mav.signing.sign_outgoing = key, True
            self.mav.signing.timestamp = int((time.time() - 1_420_070_400) * 1e5)

    def send(self, msg, to) -> bytes:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sock.sendto(data, to)
        return data


def _param(sim, name: str) -> float:
    sim.mav.mav.param_request_read_send(sim.sysid, 1, name.encode(), -1)
    return sim.wait_message("PARAM_VALUE", lambda m: m.param_id == name, timeout=5.0).param_value


def _param_set(name: str, value: float, sysid: int):
    return M.MAVLink_param_set_message(sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)


def test_signed_frames_only_obeyed_and_every_frame_signed():
    key = key_from_text(PASSPHRASE)
    with Simulation(lockstep=True, seed=3, signing_key=PASSPHRASE) as sim:
        sim.sleep(1.0)
        signing = sim.mav.mav.signing
        # everything the vehicle sent verified with the key (pymavlink drops what does not), and it sent plenty
        assert signing.goodsig_count > 50 and signing.badsig_count == 0 and signing.unsigned_count == 0
        state = Path(sim._run.state_dir)
        kept = state / "signing-instance0.json"
        assert stat.S_IMODE(os.stat(kept).st_mode) == 0o600 and key.hex() in kept.read_text()

        # signed: obeyed
        assert sim.set_param("MPC_XY_CRUISE", 4.5) == pytest.approx(4.5)
        vehicle = next(iter(sim.mav.clients))  # the address the vehicle sends from (udpin: pymavlink keeps it)
        # unsigned, wrongly signed: ignored, and said (once per message type)
        _Stranger(None).send(_param_set("MPC_XY_CRUISE", 6.0, sim.sysid), vehicle)
        _Stranger(key_from_text("wrong")).send(_param_set("MPC_XY_CRUISE", 7.0, sim.sysid), vehicle)
        sim.wait_statustext("Unsigned or badly signed PARAM_SET ignored")
        sim.sleep(0.5)
        assert _param(sim, "MPC_XY_CRUISE") == pytest.approx(4.5)

        # a replayed signed frame: ignored (its timestamp is not newer than its stream's last)
        frame = _param_set("MPC_XY_CRUISE", 5.0, sim.sysid).pack(sim.mav.mav)
        sim.mav.mav.seq = (sim.mav.mav.seq + 1) & 0xFF
        sim.mav.port.sendto(frame, vehicle)
        sim.wait_message("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE" and abs(m.param_value - 5) < 1e-6)
        assert sim.set_param("MPC_XY_CRUISE", 5.5) == pytest.approx(5.5)
        _Stranger(None).sock.sendto(frame, vehicle)  # the same bytes from elsewhere
        sim.mav.port.sendto(frame, vehicle)
        sim.sleep(0.5)
        assert _param(sim, "MPC_XY_CRUISE") == pytest.approx(5.5)

        # an unsigned SETUP_SIGNING does not change the key: signed commands still obeyed
        stranger_key = key_from_text("takeover")
        _Stranger(None).send(M.MAVLink_setup_signing_message(sim.sysid, 1, list(stranger_key), 1), vehicle)
        sim.wait_statustext("Unsigned or badly signed SETUP_SIGNING ignored")
        assert sim.set_param("MPC_XY_CRUISE", 4.0) == pytest.approx(4.0)
        # a signed one does: from then on the new key is the one
        new_key = key_from_text("new passphrase")
        sim.mav.mav.setup_signing_send(sim.sysid, 1, list(new_key), signing.timestamp)
        sim.wait_statustext("Signing key set")
        sim.mav.setup_signing(new_key, sign_outgoing=True)
        assert sim.set_param("MPC_XY_CRUISE", 3.5) == pytest.approx(3.5)
        assert new_key.hex() in kept.read_text()


def _mavproxy():
    return shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


def test_mavproxy_signing_setup_and_key(tmp_path):
    pexpect = pytest.importorskip("pexpect")
    port = free_udp_port()
    with Simulation(lockstep=False, speed=1.0, seed=4, autopilot_args=["--mavlink", f"udpout:127.0.0.1:{port}"],
                    params={"NAV_DLL_ACT": 0}) as sim:

        def mavproxy():
            return pexpect.spawn(sys.executable, [_mavproxy(), f"--master=udpin:127.0.0.1:{port}", "--no-state",
                                                  "--default-modules=param,signing,cmdlong", "--cmd=",
                                                  "--target-system", str(sim.sysid)],
                                 encoding="utf-8", timeout=60, cwd=str(tmp_path),
                                 env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})

        def mavproxy_sets(child, value: float) -> bool:
            child.sendline(f"param set MIS_TAKEOFF_ALT {value}")
            try:
                sim.wait_until(lambda: "PARAM_VALUE" in sim.messages and sim.messages["PARAM_VALUE"].param_id ==
                               "MIS_TAKEOFF_ALT" and abs(sim.messages["PARAM_VALUE"].param_value - value) < 1e-6,
                               4.0, "MAVProxy's PARAM_SET")
                return True
            except AssertionError:
                return False

        child = mavproxy()
        try:
            child.expect(f"Detected vehicle {sim.sysid}:1")
            child.expect(r"Received \d+ parameters", timeout=60)  # MAVProxy sets only parameters it has fetched
            child.sendline("signing setup sesame")
            child.expect("Sent secret_key")
            sim.wait_statustext("Signing key set")
            # the vehicle signs now; MAVProxy, holding the key, is obeyed
            assert mavproxy_sets(child, 6.5)
            assert sim.mav.mav.signing.sig_count > 0  # this unsigned side sees signed frames
            # our unsigned PARAM_SET: ignored
            sim.mav.mav.param_set_send(sim.sysid, 1, b"MIS_TAKEOFF_ALT", 9.0, M.MAV_PARAM_TYPE_REAL32)
            sim.wait_statustext("Unsigned or badly signed PARAM_SET ignored")
        finally:
            child.sendeof()
            child.close(force=True)
        # a fresh MAVProxy without the key is ignored; with `signing key PASSPHRASE` obeyed again
        child = mavproxy()
        try:
            child.expect(f"Detected vehicle {sim.sysid}:1")
            child.sendline("param fetch MIS_TAKEOFF_ALT")  # its list download is ignored: it asks unsigned
            assert not mavproxy_sets(child, 7.5)
            child.sendline("signing key sesame")
            child.sendline("param fetch")
            child.expect(r"Received \d+ parameters", timeout=60)
            assert mavproxy_sets(child, 8.5)
        finally:
            child.sendeof()
            child.close(force=True)
