"""The validation run's MCAP log: every row and every trace, self-describing JSON channels, like the flight logs'
metadata (command line, version, git revision). `quadsitl validate` writes it next to its plots."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from quadsitl import __version__
from quadsitl.log.writer import git_revision
from tools.validation.report import Row, Trace

ROW_SCHEMA = {"type": "object", "properties": {
    "scenario": {"type": "string"}, "quantity": {"type": "string"}, "seed": {"type": "number"},
    "sim": {"type": "number"}, "tolerance": {"type": ["number", "null"]}, "pass": {"type": "boolean"}}}
SAMPLE_SCHEMA = {"type": "object", "properties": {"t": {"type": "number", "description": "sim time, s"},
                                                  "values": {"type": "object", "additionalProperties":
                                                             {"type": "number"}}}}


def write_validation_log(path: Path, rows: list[Row], traces: list[Trace]) -> Path:
    from numba.core import config

    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="quadsitl", library=f"quadsitl {__version__}")
        writer.add_metadata("run", {"process": "validate", "command_line": json.dumps(sys.argv),
                                    "quadsitl_version": __version__, "git_revision": git_revision(),
                                    "numba_jit": "off" if config.DISABLE_JIT else "on", "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                     time.gmtime())})
        row_schema = writer.register_schema("quadsitl.ValidationRow", "jsonschema", json.dumps(ROW_SCHEMA).encode())
        sample_schema = writer.register_schema("quadsitl.ValidationSample", "jsonschema",
                                               json.dumps(SAMPLE_SCHEMA).encode())
        rows_channel = writer.register_channel("/validate/rows", "json", row_schema)
        for k, row in enumerate(rows):
            writer.add_message(rows_channel, log_time=k, publish_time=k, data=json.dumps(row.as_dict()).encode(),
                               sequence=k)
        for trace in traces:
            channel = writer.register_channel(f"/validate/{trace.scenario}", "json", sample_schema,
                                              metadata={"title": trace.title, "unit": trace.ylabel})
            names = list(trace.series)
            for i, t in enumerate(trace.time_s):
                values = {n: float(trace.series[n][i]) for n in names if i < len(trace.series[n])}
                ns = int(round(t * 1e9))
                writer.add_message(channel, log_time=ns, publish_time=ns,
                                   data=json.dumps({"t": t, "values": values}).encode(), sequence=i)
        writer.finish()
    return path
