"""MAVLink 2 signing on the ground links, as ArduPilot's GCS_Signing.cpp does it.

A 32-byte key comes from `--signing-key` (a passphrase, whose SHA-256 is the key as MAVProxy's `signing setup` makes
it; 64 hex digits, the key itself; or @FILE holding either) or from SETUP_SIGNING, which is obeyed only when it comes
over a trusted link: signed with the current key, or while no key is set. Once a key is set the vehicle signs every
frame it sends on the ground links (each link its own link id and timestamp) and accepts only frames signed with the
key and newer than the last of their stream (link id, system, component): unsigned or badly signed ones are dropped,
except HEARTBEAT and RADIO_STATUS, which a ground station needs to find the vehicle (ArduPilot's accept list). Each
refused message type is said once and counted. The key is kept per instance next to the parameter file (mode 0600);
an all-zero key with timestamp 0 in SETUP_SIGNING turns signing off, as the MAVLink spec says.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from quadsitl.errors import UserError

M = mavlink
UNSIGNED_ACCEPTED = (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS)
EPOCH_2015_S = 1_420_070_400  # signing timestamps count 10 µs units from 2015-01-01 00:00 UTC
KEY_HEX = re.compile(r"[0-9a-fA-F]{64}")


def key_from_text(text: str) -> bytes:
    """--signing-key: PASSPHRASE (its SHA-256), 64 hex digits (the key), or @FILE (a file holding either)."""
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text().strip()
        except OSError as exc:
            raise UserError(f"--signing-key {text}: cannot read the key file ({exc.strerror})") from None
        if text.startswith("@"):
            raise UserError("--signing-key: a key file holds a passphrase or 64 hex digits, not another @FILE")
    if not text:
        raise UserError("--signing-key: empty: expected a passphrase, 64 hex digits or @FILE")
    if KEY_HEX.fullmatch(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()  # MAVProxy: signing setup PASSPHRASE


def now_timestamp() -> int:
    """The signing timestamp of this moment (10 µs since 2015): a new stream more than a minute behind is refused."""
    return int((time.time() - EPOCH_2015_S) * 100_000)


def key_path(param_file: Path | None, instance: int) -> Path | None:
    """Where this instance's key is kept: next to its parameter file."""
    return None if param_file is None else param_file.with_name(f"signing-instance{instance}.json")


def load_key(path: Path | None) -> tuple[bytes | None, int]:
    """(key, timestamp) kept at path, or (None, 0) when there is none; a broken file is a warning."""
    if path is None or not path.exists():
        return None, 0
    try:
        data = json.loads(path.read_text())
        key = bytes.fromhex(data["key"])
        if len(key) != 32:
            raise ValueError("not 32 bytes")
        return key, int(data.get("timestamp", 0))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        from autopilot.param_store import warn

        warn(f"{path}: signing key ignored ({exc})")
        return None, 0


def save_key(path: Path, key: bytes | None, timestamp: int) -> None:
    """Keep the key (mode 0600, written whole or not at all); None removes it."""
    if key is None:
        path.unlink(missing_ok=True)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump({"key": key.hex(), "timestamp": timestamp}, f)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


class Signing:
    """The signing state of the ground links: the key, where it is kept, and what was refused for want of it."""

    def __init__(self, key: bytes | None = None, path: Path | None = None, timestamp: int = 0):
        self.key, self.path, self.timestamp = key, path, timestamp
        self.gcs = None
        self.refused: dict[int, int] = {}  # message id → unsigned or badly signed frames dropped

    @classmethod
    def for_instance(cls, option: str | None, param_file: Path | None, instance: int) -> "Signing":
        """--signing-key if given (and kept), else the key kept for this instance, else none."""
        path = key_path(param_file, instance)
        if option:
            signing = cls(key_from_text(option), path)
            if path is not None:
                save_key(path, signing.key, now_timestamp())
            return signing
        key, timestamp = load_key(path)
        return cls(key, path, timestamp)

    def attach(self, gcs) -> None:
        self.gcs = gcs
        gcs.handlers["SETUP_SIGNING"] = self.on_setup_signing
        self.apply()

    def apply(self) -> None:
        """The current key on every ground link (each its own link id), or signing off."""
        start = max(self.timestamp, now_timestamp())
        for link_id, gl in enumerate(self.gcs.links):
            s = gl.udp.mav.signing
            if self.key is None:
                s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = None, False, None
            else:
                s.secret_key, s.sign_outgoing, s.link_id = self.key, True, link_id
                s.timestamp = max(s.timestamp, start)
                s.allow_unsigned_callback = self._allow_unsigned

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        """pymavlink asks this for every unsigned or badly signed frame while a key is set."""
        if msg_id in UNSIGNED_ACCEPTED:
            return True
        count = self.refused.get(msg_id, 0)
        if count == 0 and len(self.refused) < 300:  # said once per message type (there are fewer than 300)
            name = M.mavlink_map[msg_id].msgname if msg_id in M.mavlink_map else f"message {msg_id}"
            self.gcs.ap.commander.say(f"Unsigned or badly signed {name} ignored: signing is on",
                                      M.MAV_SEVERITY_WARNING)
        if count or len(self.refused) < 300:
            self.refused[msg_id] = count + 1
        return False

    def on_setup_signing(self, msg, source) -> None:
        """Reaches here only signed with the current key, or while none is set (see _allow_unsigned)."""
        key = bytes(msg.secret_key)
        if not any(key) and msg.initial_timestamp == 0:
            self.key, self.timestamp = None, 0
            self.gcs.ap.commander.say("Signing disabled")
        else:
            self.key, self.timestamp = key, max(msg.initial_timestamp, now_timestamp())
            self.gcs.ap.commander.say("Signing key set: only signed frames are obeyed")
        if self.path is not None:
            save_key(self.path, self.key, self.timestamp)
        self.apply()
