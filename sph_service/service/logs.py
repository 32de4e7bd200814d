"""The service's structured log: one JSON object a line, on stderr.

    {"ts": "2026-12-01T10:00:00.123Z", "level": "info", "event": "run_started",
     "run_id": "20261201T100000-3fa2c1", "scene": "paper_collapse"}

``event`` is the log message; the other keys come from ``log_event``'s keywords.
Records from other libraries (numba, zenoh's Python side) come out the same way.
"""

from __future__ import annotations

import json
import logging
import sys
import time

from sph_service.protocol import json_safe

LOGGER_NAME = "sph_service.service"


class JsonLineFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        out = {"ts": f"{ts}.{int(record.msecs):03d}Z", "level": record.levelname.lower(),
               "event": record.getMessage()}
        if record.name != LOGGER_NAME:
            out["logger"] = record.name
        out.update(json_safe(getattr(record, "fields", {})))
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out, allow_nan=False)


def configure_logging(level: str = "info", stream=None) -> logging.Logger:
    """Send every log record as a JSON line to ``stream`` (stderr); returns the service logger."""
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(JsonLineFormatter())
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    return logging.getLogger(LOGGER_NAME)


def log_event(level: str, event: str, **fields) -> None:
    """Log ``event`` (a short snake_case name or a sentence) with structured fields."""
    logging.getLogger(LOGGER_NAME).log(logging.getLevelName(level.upper()), event, extra={"fields": fields})
