"""The MAVLink parameter protocol: list, read and set, with a constant param_count, stable indices and bytewise
encoding of integers. A refused PARAM_SET is answered with the current value (and a STATUSTEXT saying why)."""

from __future__ import annotations

from collections import OrderedDict

from pymavlink.dialects.v20 import common as mavlink

from autopilot.gcs.telemetry import param_set_value, param_value_float
from autopilot.params import BY_NAME, DEFINITIONS, INT, ParamError

M = mavlink
PARAMS_PER_FRAME = 8  # PARAM_VALUEs of a list download per frame (the full list in ~30 frames)
LISTS_AT_ONCE = 4  # list downloads in progress; a further request replaces the oldest


class ParamService:
    def __init__(self, gcs):
        self.gcs = gcs
        self.names = [d.name for d in DEFINITIONS]
        self.changed: set[str] = set()  # set over MAVLink: what the parameter file keeps
        self.lists: OrderedDict = OrderedDict()  # (link name, address) → [source, next index] of a list download

    @property
    def params(self):
        return self.gcs.ap.params

    def value_message(self, name: str):
        d = BY_NAME[name]
        is_int = d.kind == INT
        kind = M.MAV_PARAM_TYPE_INT32 if is_int else M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(name.encode(), param_value_float(self.params[name], is_int), kind,
                                             len(self.names), self.params.index(name))

    def on_request_list(self, msg, source) -> None:
        """Start (or restart) a list download for the peer that asked; update() sends it a few per frame."""
        key = (source[0].name, source[1])
        self.lists.pop(key, None)
        self.lists[key] = [source, 0]
        while len(self.lists) > LISTS_AT_ONCE:
            self.lists.popitem(last=False)

    def update(self) -> None:
        """The next PARAMS_PER_FRAME values of the list downloads in progress, shared between them."""
        budget = PARAMS_PER_FRAME
        while self.lists and budget > 0:
            key, state = next(iter(self.lists.items()))
            source, index = state
            self.gcs.reply(self.value_message(self.names[index]), source)
            budget -= 1
            state[1] = index + 1
            self.lists.move_to_end(key)
            if state[1] >= len(self.names):
                del self.lists[key]

    def on_request_read(self, msg, source) -> None:
        if msg.param_index >= 0:
            if msg.param_index >= len(self.names):
                self.gcs.refusal("PARAM_REQUEST_READ",
                                 f"PARAM_REQUEST_READ: param_index {msg.param_index}: no such parameter")
                return
            name = self.names[msg.param_index]
        else:
            name = _name(msg.param_id)
            if name not in BY_NAME:
                self.gcs.refusal("PARAM_REQUEST_READ", f"PARAM_REQUEST_READ: unknown parameter {name!r} (param_id)")
                return
        self.gcs.reply(self.value_message(name), source)

    def on_set(self, msg, source) -> None:
        name = _name(msg.param_id)
        d = BY_NAME.get(name)
        if d is None:
            self.gcs.refusal("PARAM_SET", f"PARAM_SET refused: unknown parameter {name!r} (param_id)")
            return
        value = param_set_value(msg.param_value, msg.param_type, d.kind == INT)
        try:
            self.params.set(name, value)
            self.changed.add(name)
            self.gcs.ap.save_params(self.changed)
        except ParamError as exc:
            self.gcs.refusal("PARAM_SET", f"PARAM_SET refused: param_value: {exc}")
        # the answer is the value now in force (the new one, or the old one echoed on refusal), to every link
        self.gcs.send(self.value_message(name))


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\0", 1)[0].strip()
