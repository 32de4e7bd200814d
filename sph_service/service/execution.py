"""Executing one run: its directory, its observers, its end (whatever the end is).

Every run leaves ``<recordings>/<run-id>/`` with ``scene.toml`` and ``metrics.json``,
and, once the engine started, ``run.mcap`` and ``run.rrd`` finished with the run's
status -- done, failed, cancelled, or interrupted when the service was stopped.

Observers of a run: the two recorders (on a thread of their own, BackgroundObserver),
the live publisher (queue + thread, never waits) and the tracker that keeps the Run
record current for status queries.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable

import zenoh

from sph_service.build import build_simulation
from sph_service.engine.observer import Frame, RunInfo
from sph_service.observers._common import run_info_to_dict
from sph_service.observers.mcap_recorder import McapRecorder
from sph_service.observers.multi import Fanout
from sph_service.observers.rerun_recorder import RerunRecorder
from sph_service.protocol import Keys, json_safe
from sph_service.runner import run_scene
from sph_service.scene import scene_to_toml
from sph_service.service.background import BackgroundObserver
from sph_service.service.logs import log_event
from sph_service.service.publisher import FramePublisher
from sph_service.service.runs import RUN_FILES, Run

INTERRUPTED_REASON = "the service was stopped while the run was in progress"


@dataclass
class RunEnvironment:
    """What a run needs from the service."""

    session: zenoh.Session
    keys: Keys
    flush_interval_s: float
    publish_queue: int
    stopping: threading.Event
    on_status: Callable[[Run], None]  # publishes a status change


def write_json(path: os.PathLike, obj) -> None:
    """Write JSON so that a reader never sees half a file (write aside, then rename)."""
    tmp = f"{os.fspath(path)}.tmp"
    with open(tmp, "w") as f:
        json.dump(json_safe(obj), f, indent=2, allow_nan=False)
        f.write("\n")
    os.replace(tmp, path)


def prepare_directory(run: Run) -> None:
    """Create the run's directory (it must not exist) with the resolved scene."""
    run.directory.mkdir(parents=True, exist_ok=False)
    (run.directory / RUN_FILES["scene"]).write_text(scene_to_toml(run.scene))


def finish(run: Run, env: RunEnvironment, status: str, reason: str | None, metrics: dict | None = None) -> None:
    """Record the run's end: metrics.json, the Run record, a status publication, a log line."""
    metrics = dict(metrics or {})
    metrics.update(run_id=run.run_id, status=status, reason=reason)
    write_json(run.directory / RUN_FILES["metrics"], metrics)
    run.update(status=status, reason=reason, metrics=json_safe(metrics), ended=time.time())
    env.on_status(run)
    log_event("warning" if status in ("failed", "interrupted") else "info", "run_ended",
              run_id=run.run_id, status=status, reason=reason, steps=metrics.get("steps"),
              wall_time_s=metrics.get("wall_time_s"))


def flushed_frames(recorders) -> dict[str, int]:
    """Frames on disk at each recorder's last flush (what a SIGKILL leaves), by file kind."""
    return {r.path.rsplit(".", 1)[-1]: r.flushed_frames for r in recorders}


class RunTracker:
    """Observer copying a run's progress into its Run record (what status replies say)
    and its log lines into the service log."""

    def __init__(self, run: Run, recorders, publisher: FramePublisher):
        self.run = run
        self.recorders = recorders
        self.publisher = publisher

    def on_start(self, info: RunInfo) -> None:
        self.run.update(run_info=run_info_to_dict(info))

    def on_frame(self, frame: Frame) -> None:
        self.run.update(
            step=int(frame.step), time=float(frame.time), frames=self.run.frames + 1,
            scalars=json_safe(frame.scalars), frames_published=self.publisher.published,
            frames_dropped=self.publisher.dropped,
            frames_flushed=flushed_frames(self.recorders),
        )  # fmt: skip

    def on_log(self, time: float, level: str, message: str) -> None:
        lvl = level if level in ("debug", "info", "warning", "error") else "info"
        log_event(lvl, message, run_id=self.run.run_id, sim_time=time)

    def on_end(self, status: str, metrics: dict) -> None:
        pass


class EndOfRun:
    """Forwards every call to ``inner``; at the end, a run stopped by the service's
    shutdown (rather than by a cancel) becomes "interrupted", in the recordings too."""

    def __init__(self, inner, run: Run, stopping: threading.Event):
        self.inner = inner
        self.run = run
        self.stopping = stopping
        self.status: str | None = None
        self.metrics: dict = {}

    def on_start(self, info):
        self.inner.on_start(info)

    def on_frame(self, frame):
        self.inner.on_frame(frame)

    def on_log(self, time, level, message):
        self.inner.on_log(time, level, message)

    def on_end(self, status: str, metrics: dict) -> None:
        metrics = dict(metrics)
        if status == "cancelled" and self.stopping.is_set() and not self.run.cancel_requested.is_set():
            status = "interrupted"
            metrics.update(status=status, reason=INTERRUPTED_REASON, end_reason=status)
            self.inner.on_log(self.run.time, "warning", f"interrupted: {INTERRUPTED_REASON}")
        self.status, self.metrics = status, metrics
        self.inner.on_end(status, metrics)


def execute_run(run: Run, env: RunEnvironment) -> None:
    """Run ``run`` to its end in this thread; never raises."""
    if run.cancel_requested.is_set() or env.stopping.is_set():
        finish(run, env, "cancelled" if run.cancel_requested.is_set() else "interrupted",
               "stopped before the run started")
        return
    run.update(status="running", started=time.time())
    env.on_status(run)
    log_event("info", "run_started", run_id=run.run_id, scene=run.scene.name)
    try:
        sim = build_simulation(run.scene)
    except Exception as exc:  # SceneError (e.g. too many grains), or a build bug
        finish(run, env, "failed", f"build: {exc}")
        return
    d, flush = run.directory, env.flush_interval_s
    recorders = [McapRecorder(d / RUN_FILES["mcap"], flush_interval_s=flush),
                 RerunRecorder(d / RUN_FILES["rrd"], recording_id=run.run_id, flush_interval_s=flush)]
    publisher = FramePublisher.declare(env.session, env.keys.run(run.run_id, "state"),
                               env.keys.run(run.run_id, "scalars"), run.run_id, env.publish_queue)
    recording = Fanout(recorders)
    background = BackgroundObserver(recording, name=f"record-{run.run_id}")
    fanout = Fanout([background, publisher, RunTracker(run, recorders, publisher)])
    end = EndOfRun(fanout, run, env.stopping)
    try:
        run_scene(run.scene, [end], run_id=run.run_id, sim=sim,
                  should_stop=lambda: run.cancel_requested.is_set() or env.stopping.is_set())
        status, metrics = end.status, end.metrics
    except Exception as exc:  # a bug below the runner: still finish the recordings
        log_event("error", "run_crashed", run_id=run.run_id, error=repr(exc))
        status = "failed"
        metrics = {"status": status, "reason": f"internal error: {type(exc).__name__}: {exc}"}
        if end.status is None:
            end.on_end(status, metrics)
    finally:
        background.close()  # every call handled: the recorders are this thread's again
        for rec in recorders:
            try:
                rec.close()
            except Exception as exc:
                log_event("error", "recording_close_failed", run_id=run.run_id, path=rec.path, error=repr(exc))
        publisher.close()
    metrics.update(frames_published=publisher.published, frames_dropped=publisher.dropped,
                   observer_errors=[f"{type(e.observer).__name__}.{e.method}: {e.exception!r}"
                                    for e in recording.errors + fanout.errors])
    run.update(frames_published=publisher.published, frames_dropped=publisher.dropped,
               frames_flushed=flushed_frames(recorders))
    finish(run, env, status, metrics.get("reason"), metrics)
