"""Flight logs: MCAP files written by the plant and the autopilot, read back by the tools, shown in rerun.

- `schema`: every channel's protobuf schema, defined once as a table (also rendered into docs/log-format.md);
- `pipe`: `LogPipe`, a process's end of its logger: records handed over as bytes, one write per frame;
- `logger`: the logger process (`python -m quadsitl.log.logger`): decodes the records, builds the protobuf messages,
  writes the file and feeds the live view, on the other core;
- `writer`: `FlightLog`, the file on `mcap`'s Writer (zstd chunks, flushed every 0.5 s of sim time), and the metadata;
- `recording`: what the recorders (sitl/recorder.py, autopilot/recorder.py) share: log path, live view, link taps;
- `reader`: `open_logs`, which reads complete, truncated (killed) and several files as one time-ordered stream;
- `view`: the rerun view (entities, blueprint), fed live by the logger or by `quadsitl replay` from a log.

Import `quadsitl.log.view` only where rerun is wanted: importing rerun costs about 0.4 s.
"""
