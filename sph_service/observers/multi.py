"""Fan one run's observer calls out to several observers, isolating their failures."""

from __future__ import annotations

import logging
import traceback
from dataclasses import dataclass
from typing import Any, Iterable

from sph_service.engine.observer import Frame, Observer, RunInfo

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ObserverError:
    """One exception raised by one observer in one call."""

    observer: Any
    method: str
    exception: BaseException
    traceback: str


class Fanout:
    """An Observer that forwards every call to each of ``observers``, in order.

    An exception in one observer is caught, logged and appended to ``errors``; the
    other observers still get the call, and the failing one keeps getting later calls
    (on_end included, so it can close its file). At most ``max_errors`` errors are
    kept; ``error_count`` counts them all.
    """

    def __init__(self, observers: Iterable[Observer], max_errors: int = 100):
        self.observers = list(observers)
        self.errors: list[ObserverError] = []
        self.error_count = 0
        self.max_errors = int(max_errors)

    def _call(self, method: str, *args) -> None:
        for obs in self.observers:
            try:
                getattr(obs, method)(*args)
            except Exception as exc:
                self.error_count += 1
                if len(self.errors) < self.max_errors:
                    self.errors.append(ObserverError(obs, method, exc, traceback.format_exc()))
                log.exception("observer %r failed in %s", obs, method)

    def on_start(self, info: RunInfo) -> None:
        self._call("on_start", info)

    def on_frame(self, frame: Frame) -> None:
        self._call("on_frame", frame)

    def on_log(self, time: float, level: str, message: str) -> None:
        self._call("on_log", time, level, message)

    def on_end(self, status: str, metrics: dict) -> None:
        self._call("on_end", status, metrics)
