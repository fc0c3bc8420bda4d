"""Where run output goes: the log directory and run names stamped with UTC start time."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from quadsitl.errors import UserError

DEFAULT_LOG_DIR = Path("logs")
RUN_STAMP_ENV = "QUADSITL_RUN_STAMP"  # set by `quadsitl up`, so both processes' files share one name


def utc_stamp() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


def log_dir(path: str | Path | None) -> Path:
    """The log directory, created if needed; a clear error if it cannot be."""
    directory = Path(path) if path else DEFAULT_LOG_DIR
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"log directory {str(directory)!r}: cannot create it ({exc.strerror})") from None
    if not directory.is_dir():
        raise UserError(f"log directory {str(directory)!r} is not a directory")
    return directory
