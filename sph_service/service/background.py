"""Observers called from a thread of their own, so that the engine does not wait for them.

The recorders take about a millisecond a frame for the paper's 110 grains (rerun most
of it) and tens of milliseconds for 10^5 grains; called on the engine thread, that is
time the run stands still. :class:`BackgroundObserver` hands each call to a thread
that makes it, in order: the recorders keep their one-thread rule, every frame is
still recorded, and the engine waits only when the recorders fall ``max_pending``
calls behind.
"""

from __future__ import annotations

import collections
import threading

from sph_service.engine.observer import Frame, RunInfo


class BackgroundObserver:
    """Forward observer calls to ``inner`` from a worker thread, in call order.

    max_pending: calls waiting at most; beyond it the engine thread waits for room
    (nothing is dropped). ``on_end`` waits until ``inner`` has handled every call,
    its own included, so the recordings are finished when it returns.
    """

    def __init__(self, inner, max_pending: int = 16, name: str = "record"):
        self.inner = inner
        self._max = max(1, int(max_pending))
        self._calls: collections.deque = collections.deque()
        self._cond = threading.Condition()
        self.errors: list[tuple[str, BaseException]] = []  # what ``inner`` raised (a Fanout raises nothing)
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def _put(self, method: str, *args) -> None:
        with self._cond:
            self._cond.wait_for(lambda: len(self._calls) < self._max)
            self._calls.append((method, args))
            self._cond.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._calls)
                method, args = self._calls[0]
            if method == "stop":
                return
            try:
                if method == "call":
                    args[0]()
                else:
                    getattr(self.inner, method)(*args)
            except Exception as exc:  # never leave the engine waiting on a dead thread
                self.errors.append((method, exc))
            with self._cond:
                self._calls.popleft()
                self._cond.notify_all()

    def on_start(self, info: RunInfo) -> None:
        self._put("on_start", info)

    def on_frame(self, frame: Frame) -> None:
        self._put("on_frame", frame)

    def on_log(self, time: float, level: str, message: str) -> None:
        self._put("on_log", time, level, message)

    def on_end(self, status: str, metrics: dict) -> None:
        self._put("on_end", status, metrics)
        self.close()

    def call_soon(self, fn) -> threading.Event:
        """Hand ``fn()`` to the worker thread, to be called after every call handed over
        before it; return at once with an Event set when ``fn`` has returned (or at once
        if the worker thread is gone)."""
        done = threading.Event()

        def call():
            try:
                fn()
            finally:
                done.set()

        if self._thread.is_alive():
            self._put("call", call)
        else:
            done.set()
        return done

    def wait(self, done: threading.Event) -> None:
        """Wait until ``done`` is set, or the worker thread is gone."""
        while not done.wait(0.5) and self._thread.is_alive():
            pass

    def call_and_wait(self, fn) -> None:
        """Call ``fn()`` on the worker thread once every call handed over before it was
        made, and wait until it returned (a barrier: e.g. flush what was recorded)."""
        self.wait(self.call_soon(fn))

    def close(self, timeout: float | None = None) -> None:
        """Handle what is pending, then stop the thread. Idempotent."""
        if self._thread.is_alive():
            self._put("stop")
            self._thread.join(timeout)
