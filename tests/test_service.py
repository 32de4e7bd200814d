"""The zenoh service, driven over zenoh like any client: a real `serve` process on a
free loopback port, multicast scouting off.

Runs reuse the shipped scenes' structures (paper_collapse, paper_hydrostatic) with
short end times, so numba compiles nothing new. Waits are on conditions with timeouts.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numba
import numpy as np
import pytest

from sph_service.engine.effects import EFFECTS
from sph_service.engine.kernels import KERNELS
from sph_service.observers.frame_codec import decode_frame, decode_header, run_id_hash
from sph_service.observers.recovery import read_mcap, read_rrd
from sph_service.protocol import ProtocolError, encode_body, json_safe
from sph_service.scene import configs_dir
from tests._net import free_port, wait_until
from tests._service import (
    DIVERGING, HELD, KEYS, MANY_FRAMES, SHORT, STUCK_SUBSCRIBER, Collector, ServiceProcess, _rerun_cli, frame_of,
    metrics_file, status_json, statuses_of, wait_final,
)  # fmt: skip

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    s = ServiceProcess(tmp_path_factory.mktemp("service"))
    yield s
    assert s.close() == 0, s.log_path.read_text()[-3000:]


@pytest.fixture(scope="module")
def finished_run(svc):
    """A short run watched from before its submission: statuses, frames, scalars."""
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    frames = Collector(svc.session, KEYS.run("*", "state"), frame_of)
    scalars = Collector(svc.session, KEYS.run("*", "scalars"), status_json)
    try:
        reply = svc.client.submit("paper_collapse", SHORT)
        rid = reply["run_id"]
        statuses.wait(lambda items: "done" in statuses_of(items, rid), 60, "status done")
        results = svc.client.results(rid)
        n = results["metrics"]["frames"]
        mine = lambda items: [(f, h) for k, f, h in items if k == KEYS.run(rid, "state")]  # noqa: E731
        got = mine(frames.wait(lambda items: len(mine(items)) >= n, 30, f"{n} frames"))
        sc = scalars.wait(lambda items: sum(s["run_id"] == rid for s in items) >= n, 30, "scalars")
        return {"reply": reply, "run_id": rid, "statuses": statuses_of(statuses.items, rid),
                "frames": [f for f, _ in got], "hashes": {h for _, h in got},
                "scalars": [s for s in sc if s["run_id"] == rid], "results": results,
                "status": svc.client.status(rid)}
    finally:
        for c in (statuses, frames, scalars):
            c.close()


# -- queries ---------------------------------------------------------------------------


def test_info_and_liveliness(svc):
    info = svc.client.info()
    assert info["protocol"] == 1 and info["service"] == "sph-service"
    assert set(info["effects"]) == set(EFFECTS)
    assert info["kernels"] == list(KERNELS)
    assert "paper_collapse" in info["scenes"] and info["workers"] == 2
    assert {"max_queued", "max_request_bytes", "max_particles", "publish_queue"} <= set(info["limits"])
    assert info["frame_layout"] == {"magic": "SPHF", "version": 1, "header_bytes": 40}
    tokens = [r.ok.key_expr for r in svc.session.liveliness().get(KEYS.alive, timeout=5) if r.ok]
    assert [str(k) for k in tokens] == [KEYS.alive]
    ids = [str(r.ok.key_expr) for r in svc.session.liveliness().get(KEYS.service_id(), timeout=5) if r.ok]
    assert ids == [KEYS.service_id(info["service_id"])] and len(info["service_id"]) == 16


def test_submit_streams_frames_and_status_transitions(finished_run):
    rid = finished_run["run_id"]
    assert finished_run["reply"]["keys"]["state"] == KEYS.run(rid, "state")
    assert finished_run["statuses"] == ["queued", "running", "done"]
    frames = finished_run["frames"]
    metrics = finished_run["results"]["metrics"]
    assert len(frames) == metrics["frames"] == 6
    assert finished_run["hashes"] == {run_id_hash(rid)}
    assert [f.step for f in frames] == sorted(f.step for f in frames)
    assert frames[-1].time == pytest.approx(0.1) and frames[-1].step == metrics["steps"]
    assert all(f.positions.shape == (110, 2) for f in frames)
    assert [s["step"] for s in finished_run["scalars"]] == [f.step for f in frames]
    st = finished_run["status"]
    assert st["status"] == "done" and st["progress"] == 1.0 and st["step"] == metrics["steps"]
    assert st["frames_published"] == 6 and st["run_info"]["n_particles"] == 110
    assert finished_run["results"]["files"] == {"mcap": "run.mcap", "rrd": "run.rrd", "scene": "scene.toml",
                                                "metrics": "metrics.json"}


def test_recordings_match_what_was_published(svc, finished_run):
    rid = finished_run["run_id"]
    published = finished_run["frames"]
    d = svc.run_dir(rid)
    assert metrics_file(svc, rid)["status"] == "done"
    assert tomllib.loads((d / "scene.toml").read_text())["end_time"] == 0.1
    for rec in (read_mcap(d / "run.mcap"), read_rrd(d / "run.rrd")):
        assert rec.complete and rec.end["status"] == "done", rec.stopped_reason
        assert len(rec.frames) == len(published)
        assert rec.info["n_particles"] == published[-1].positions.shape[0] == 110
        last, pub = rec.frames[-1], published[-1]
        assert np.array_equal(last.positions[np.argsort(last.ids)], pub.positions[np.argsort(pub.ids)])
        assert [f.step for f in rec.frames] == [f.step for f in published]


def test_bad_requests_get_error_replies(svc):
    c = svc.client

    def err(key, body=None, raw=None) -> dict:
        replies = list(svc.session.get(key, payload=raw if raw is not None else
                                       (encode_body(body) if body is not None else None), timeout=10))
        assert len(replies) >= 1 and all(r.err is not None for r in replies)
        body = json.loads(replies[0].err.payload.to_bytes())
        assert body.pop("service_id") == info["service_id"]  # every reply says which service sent it
        return body

    info = c.info()
    assert err(KEYS.submit) == {"protocol": 1, "error": "bad_request", "field": "scene",
                                "reason": "a scene is required: a shipped scene's name or a table"}
    assert err(KEYS.submit, {"scene": "nope"})["field"] == "scene"
    assert err(KEYS.submit, {"scene": str(configs_dir() / "paper_collapse.toml")})["error"] == "invalid_scene"
    e = err(KEYS.submit, {"scene": "paper_collapse", "overrides": {"material.sound_speed": -1.0}})
    assert e["error"] == "invalid_scene" and e["field"] == "material.sound_speed"
    assert err(KEYS.submit, {"scene": {"name": "x"}})["error"] == "invalid_scene"
    assert err(KEYS.submit, raw=b'{"scene": "paper_collapse", "protocol": 2}')["error"] == "unsupported_protocol"
    assert err(KEYS.submit, raw=b"not json")["error"] == "bad_request"
    assert err(KEYS.run("*", "cancel"))["error"] == "wildcard_refused"
    assert err(KEYS.run("20000101T000000-000000", "status"))["error"] == "not_found"
    with pytest.raises(ProtocolError) as exc:
        c.status("not-a-run")
    assert exc.value.error == "not_found"
    big = {"scene": "paper_collapse", "overrides": {"geometry.per_layer": 3000, "geometry.layers": 1000}}
    assert err(KEYS.submit, big)["field"] == "geometry"


def test_inline_scene_runs(svc):
    table = tomllib.loads((configs_dir() / "paper_collapse.toml").read_text())
    table["end_time"] = 0.04
    rid = svc.client.submit(table)["run_id"]
    st = wait_final(svc.client, rid)
    assert st["status"] == "done" and st["source"] == "inline" and st["frames"] == 3


# -- runs side by side -----------------------------------------------------------------


def test_two_runs_at_once(svc):
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    try:
        a = svc.client.submit("paper_collapse", {"end_time": 0.5})["run_id"]
        b = svc.client.submit("paper_collapse", {"end_time": 0.5})["run_id"]
        items = statuses.wait(lambda it: all("done" in statuses_of(it, r) for r in (a, b)), 90, "both done")
    finally:
        statuses.close()
    order = [(s["run_id"], s["status"]) for s in items if s["run_id"] in (a, b)]
    first_end = min(order.index((r, "done")) for r in (a, b))
    assert (a, "running") in order[:first_end] and (b, "running") in order[:first_end]
    ma, mb = (svc.client.results(r)["metrics"] for r in (a, b))
    # the same scene twice: measured equal (2026-12-18); rel 1e-9 is room for round-off only
    assert ma["steps"] == mb["steps"] and ma["final_height"] == pytest.approx(mb["final_height"], rel=1e-9)


def test_failed_run_beside_a_good_one(svc):
    bad = svc.client.submit("paper_collapse", DIVERGING)["run_id"]
    good = svc.client.submit("paper_collapse", SHORT)["run_id"]
    with pytest.raises(ProtocolError) as unbuildable:  # caps are decided at submission, not at build
        svc.client.submit("paper_collapse", {"limits.max_particles": 10, "end_time": 0.1})
    assert unbuildable.value.error == "invalid_scene" and unbuildable.value.field == "geometry"
    assert "limits.max_particles = 10" in unbuildable.value.reason
    st_bad, st_good = (wait_final(svc.client, r) for r in (bad, good))
    assert st_good["status"] == "done"
    assert st_bad["status"] == "failed" and "diverged" in st_bad["reason"]
    assert metrics_file(svc, bad)["status"] == "failed"
    rec = read_mcap(svc.run_dir(bad) / "run.mcap")
    assert rec.complete and rec.end["status"] == "failed"
    assert any(level == "ERROR" and "diverged" in text for _, level, text in rec.logs)
    assert any(e["event"].startswith("diverged") and e.get("run_id") == bad for e in svc.events())


def test_cancel_running_and_queued_runs(svc):
    """Two held runs occupy both workers (status events say running), so the third is
    queued for as long as the test needs, whatever the machine's speed."""
    c = svc.client
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    scalars = Collector(svc.session, KEYS.run("*", "scalars"), status_json)
    try:
        r1, r2 = (c.submit("paper_collapse", HELD) for _ in range(2))
        ids = [r["run_id"] for r in (r1, r2)]
        statuses.wait(lambda it: all("running" in statuses_of(it, r) for r in ids), 60, "both running")
        r3 = c.submit("paper_collapse", HELD)
        assert r3["queue_position"] == 1 and c.status(r3["run_id"])["status"] == "queued"
        third = c.cancel(r3["run_id"])
        assert third == {"protocol": 1, "run_id": r3["run_id"], "cancelled": True, "status": "cancelled",
                         "service_id": c.info()["service_id"]}
        assert metrics_file(svc, r3["run_id"])["status"] == "cancelled"
        assert not (svc.run_dir(r3["run_id"]) / "run.mcap").exists()
        scalars.wait(lambda it: all(sum(s["run_id"] == r for s in it) >= 2 for r in ids), 60, "two frames each")
        for r in ids:
            assert c.cancel(r)["cancelled"] is True
        statuses.wait(lambda it: all("cancelled" in statuses_of(it, r) for r in ids), 30, "both cancelled")
    finally:
        statuses.close()
        scalars.close()
    for r in ids:
        st = c.status(r)
        assert st["status"] == "cancelled" and 0 < st["progress"] < 1
        rec = read_mcap(svc.run_dir(r) / "run.mcap")
        assert rec.complete and rec.end["status"] == "cancelled"
    assert c.cancel(r1["run_id"])["cancelled"] is False


def test_stuck_subscriber_does_not_slow_the_run(svc):
    c = svc.client
    base = wait_final(c, c.submit("paper_collapse", MANY_FRAMES)["run_id"])
    assert base["status"] == "done"
    stuck = subprocess.Popen([sys.executable, "-c", STUCK_SUBSCRIBER, svc.endpoint, KEYS.run("*", "state")],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    live = Collector(svc.session, KEYS.run("*", "state"), lambda s: 1)
    try:
        assert stuck.stdout.readline().strip() == "ready"
        st = wait_final(c, c.submit("paper_collapse", MANY_FRAMES)["run_id"])
    finally:
        live.close()
        stuck.kill()
        stuck.wait()
    assert st["status"] == "done" and st["frames"] == base["frames"] > 900
    wall, wall_base = st["metrics"]["wall_time_s"], base["metrics"]["wall_time_s"]
    assert wall < 3.0 * wall_base + 3.0, (wall, wall_base)
    assert st["frames_published"] + st["frames_dropped"] == st["frames"]
    assert len(live.items) > 0  # a healthy subscriber beside the stuck one still gets frames


class BlockingPublisher:
    """A zenoh publisher stand-in whose put() waits until released: a link that is stuck."""

    def __init__(self, blocked: bool = True):
        self.release = threading.Event()
        if not blocked:
            self.release.set()
        self.entered = threading.Event()
        self.payloads: list[bytes] = []

    def put(self, payload) -> None:
        self.entered.set()
        self.release.wait()
        self.payloads.append(payload)

    def undeclare(self) -> None:
        pass


def test_a_blocked_publication_never_makes_the_engine_wait():
    from tests._synthetic import make_frame, make_info

    from sph_service.service.publisher import FramePublisher

    state, scalars = BlockingPublisher(), BlockingPublisher(blocked=False)
    pub = FramePublisher(state, scalars, "run-a", queue_size=4)
    info = make_info()
    frames = [make_frame(info, i) for i in range(20)]
    pub.on_start(info)
    pub.on_frame(frames[0])
    assert state.entered.wait(10)  # the publishing thread is now stuck in put()
    t0 = time.perf_counter()
    for f in frames[1:]:
        pub.on_frame(f)
    assert time.perf_counter() - t0 < 0.5  # 19 frames handed over without waiting
    assert pub.dropped == 15  # the queue kept the newest 4
    state.release.set()
    pub.on_end("done", {})
    assert [decode_frame(p).step for p in state.payloads] == [f.step for f in frames[:1] + frames[16:]]
    assert {decode_header(p).run_id_hash for p in state.payloads} == {run_id_hash("run-a")}
    assert [json.loads(p)["step"] for p in scalars.payloads] == [f.step for f in frames[:1] + frames[16:]]
    assert pub.published == 5


def test_recorders_are_called_on_one_background_thread_in_order():
    from tests._synthetic import make_frame, make_info

    from sph_service.service.background import BackgroundObserver

    gate = threading.Event()
    calls = []

    class SlowRecorder:
        def on_start(self, info):
            calls.append(("start", threading.get_ident()))

        def on_frame(self, frame):
            gate.wait()
            calls.append((frame.step, threading.get_ident()))

        def on_log(self, time, level, message):
            calls.append((message, threading.get_ident()))

        def on_end(self, status, metrics):
            calls.append((status, threading.get_ident()))

    info = make_info()
    frames = [make_frame(info, i) for i in range(3)]
    bg = BackgroundObserver(SlowRecorder(), max_pending=4)
    t0 = time.perf_counter()
    bg.on_start(info)
    for f in frames:
        bg.on_frame(f)
    bg.on_log(0.1, "info", "gate opened")
    assert time.perf_counter() - t0 < 0.5  # the engine did not wait for the slow recorder
    gate.set()
    bg.on_end("done", {})  # returns once everything is recorded
    assert [c[0] for c in calls] == ["start", *(f.step for f in frames), "gate opened", "done"]
    assert len({c[1] for c in calls}) == 1 and calls[0][1] != threading.get_ident()


@pytest.mark.parametrize("flush_seconds", [0.0, 0.003])
def test_sim_time_flush_bounds_what_a_kill_loses(flush_seconds):
    """Whenever the engine hands a frame on, a frame less than interval_s of simulated
    time older is flushed (the bound of `serve --flush-sim-interval`), whether the
    recorders keep up or fall
    behind (each flush takes 3 ms of wall-clock time while the engine does no work)."""
    from tests._synthetic import make_frame, make_info

    from sph_service.service.background import BackgroundObserver
    from sph_service.service.execution import SimTimeFlush

    class Recorder:
        def __init__(self):
            self.last = None  # simulated time of the newest frame recorded
            self.flushed = [-1.0]  # frame times on disk at each flush

        def on_frame(self, frame):
            self.last = frame.time

        def flush(self):
            time.sleep(flush_seconds)  # a slow disk: the recorders' thread falls behind
            self.flushed.append(self.last)

    info, rec = make_info(), Recorder()
    bg = BackgroundObserver(rec, max_pending=64)
    flush = SimTimeFlush(bg, [rec], interval_s=0.1)
    for i in range(60):  # frames 0.01 s apart
        frame = make_frame(info, i)
        bg.on_frame(frame)
        flush.on_frame(frame)
        assert max(rec.flushed) > frame.time - 0.1, (frame.time, rec.flushed)
    bg.close()
    assert len(rec.flushed) - 1 <= 60 // 5 + 2  # a flush every interval_s / 2, no more
    if flush_seconds > 0.0:
        assert flush.waits > 0  # it did wait: the bound is enforced, not assumed


def test_hydrostatic_check(svc):
    import sph_service.checks.hydrostatic as hydro  # a broken import fails this test, never skips it
    from sph_service.scene import load_scene

    overrides = {"geometry.layers": 4, "geometry.per_layer": 4}
    # a threshold no column meets (rms 1e-5 rho0 g H) restricted to one reference: the verdict fails on it only
    options = {"min_settle": 0.02, "max_settle": 0.04, "window": 0.01, "samples": 4,
               "max_rms": 1e-5, "reference": "top_centres"}
    reply = svc.client.check_hydrostatic("paper_hydrostatic", overrides, options, timeout=120)
    assert reply["check"] == "hydrostatic"
    got = reply["result"]
    assert set(got.pop("files")) == {"hydrostatic.json", "hydrostatic.png"}
    assert all((Path(reply["directory"]) / f).is_file() for f in ("hydrostatic.json", "hydrostatic.png"))
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # this process's OpenMP threads spin-wait: slow on a shared machine
    try:
        want = json_safe(hydro.hydrostatic_check(load_scene("paper_hydrostatic", overrides), **options))
    finally:
        numba.set_num_threads(threads)
    assert set(got) == set(want) and got["n_particles"] == want["n_particles"] == 16
    # the service's check against the same check in this process: measured equal (2026-12-18);
    # the bounds are round-off room
    assert got["settled_at"] == pytest.approx(want["settled_at"])
    assert got["surfaces"]["top_centres"]["rms_rel_error"] == pytest.approx(
        want["surfaces"]["top_centres"]["rms_rel_error"], rel=1e-6)
    assert got["verdict"]["reference"] == want["verdict"]["reference"] == "top_centres"
    assert got["verdict"]["passed"] is want["verdict"]["passed"] is False
    assert [(f["threshold"], f["surface"]) for f in got["verdict"]["failures"]] == [("max_rms", "top_centres")]
    assert got["verdict"]["failures"][0]["value"] == pytest.approx(want["verdict"]["failures"][0]["value"], rel=1e-6)
    with pytest.raises(ProtocolError) as exc:
        svc.client.check_hydrostatic("paper_hydrostatic", options={"reference": "bottom"})
    assert exc.value.field == "options.reference" and "half_layer_above" in str(exc.value)
    with pytest.raises(ProtocolError) as exc:
        svc.client.check_hydrostatic("paper_hydrostatic", options={"samples": 0.5})
    assert exc.value.field == "options.samples"


# -- stopping the service --------------------------------------------------------------



def test_sigterm_interrupts_runs_and_finishes_recordings(tmp_path):
    svc = ServiceProcess(tmp_path, workers=1)
    scalars = Collector(svc.session, KEYS.run("*", "scalars"), status_json)
    try:
        running = svc.client.submit("paper_collapse", HELD)["run_id"]
        queued = svc.client.submit("paper_collapse", HELD)["run_id"]
        scalars.wait(lambda it: sum(s["run_id"] == running for s in it) >= 3, 60, "three frames")
    finally:
        scalars.close()
        svc.session.close()
    svc.proc.send_signal(signal.SIGTERM)
    assert svc.proc.wait(60) == 0, svc.log_path.read_text()[-3000:]
    m = metrics_file(svc, running)
    assert m["status"] == "interrupted" and m["reason"]
    assert metrics_file(svc, queued)["status"] == "interrupted"
    d = svc.run_dir(running)
    mcap, rrd = read_mcap(d / "run.mcap"), read_rrd(d / "run.rrd")
    for rec in (mcap, rrd):
        assert rec.complete and rec.end["status"] == "interrupted", rec.stopped_reason
    assert len(mcap.frames) == len(rrd.frames) == m["frames"] >= 3
    assert any("interrupted" in text for _, _, text in mcap.logs)
    assert svc.event("stopped")["clean"] is True
    rerun = _rerun_cli()
    if rerun:
        env = {**os.environ, "HOME": str(tmp_path), "CI": "1"}
        out = subprocess.run([rerun, "rrd", "verify", str(d / "run.rrd")], capture_output=True, text=True,
                             env=env, timeout=60)
        assert out.returncode == 0, out.stderr


def test_sigkill_leaves_recordings_readable_up_to_the_last_flush(tmp_path):
    svc = ServiceProcess(tmp_path, workers=1, flush_interval=0.2)
    try:
        rid = svc.client.submit("paper_collapse", HELD)["run_id"]
        flushed = wait_until(lambda: (f := svc.client.status(rid)["frames_flushed"])
                             and min(f.values()) >= 3 and f, 60, "three flushed frames")
    finally:
        svc.session.close()
    svc.proc.send_signal(signal.SIGKILL)
    svc.proc.wait(30)
    d = svc.run_dir(rid)
    assert not (d / "metrics.json").exists()
    for kind, rec in (("mcap", read_mcap(d / "run.mcap")), ("rrd", read_rrd(d / "run.rrd"))):
        assert not rec.complete and rec.end is None
        assert len(rec.frames) >= flushed[kind], (kind, len(rec.frames), flushed)
        steps = [f.step for f in rec.frames]
        assert steps == sorted(set(steps)) and rec.frames[0].positions.shape == (110, 2)


# -- the main job ----------------------------------------------------------------------


def test_main_job_starts_a_service_and_stops_it(tmp_path):
    from sph_service.service.main_job import main_job

    out = io.StringIO()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    res = main_job("paper_collapse", tmp_path / "rec", overrides={"end_time": 0.04}, endpoint=endpoint,
                   progress_stream=io.StringIO(), out=out)
    text = out.getvalue()
    assert res["status"] == "done" and "starting sph-service serve" in text
    assert "stopped the service (exit code 0)" in text
    assert Path(res["directory"]).parent == (tmp_path / "rec").resolve()
    assert set(res["files"]) == {"mcap", "rrd", "scene", "metrics"}
    assert json.loads(text[text.index("{"): text.rindex("}") + 1])["status"] == "done"


def test_main_job_uses_a_running_service(svc):
    from sph_service.service.main_job import main_job

    out = io.StringIO()
    res = main_job("paper_collapse", "unused", overrides={"end_time": 0.04}, endpoint=svc.endpoint,
                   progress_stream=io.StringIO(), out=out)
    assert res["status"] == "done" and "using the service" in out.getvalue()
    assert Path(res["directory"]).parent == svc.recordings.resolve()
