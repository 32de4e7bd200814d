"""No request can hold the service (issue 19; docs/reliability.md): caps decided at
submission, cancel and SIGTERM within their bounds, memory after many runs, and the
pieces the service relies on tested without a service (chunked advance, step cap,
geometry and memory checks, bounded bodies, the scene schema).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from sph_service.observers.recovery import read_mcap, read_rrd
from sph_service.protocol import ProtocolError
from tests._net import wait_until
from tests._service import (
    HELD, KEYS, RUNAWAY, TINY, Collector, ServiceProcess, _rerun_cli, ask_raw, metrics_file, rss_mib, status_json, statuses_of, wait_final,
)  # fmt: skip

pytestmark = pytest.mark.timeout(180)


# -- no request can hold the service (issue 19) -------------------------------------------

#: how long SIGTERM may take to end the process, runs stopped and recordings finished [s]
#: (docs/reliability.md): each run stops between two engine calls of ~50 ms
SHUTDOWN_BOUND_S = 10.0
#: how long a cancelled run may take to end, its recordings finished [s] (issue 19)
CANCEL_BOUND_S = 1.0


def _verify_rrd(path: Path, home: Path) -> None:
    rerun = _rerun_cli()
    if rerun:
        out = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True,
                             env={**os.environ, "HOME": str(home), "CI": "1"}, timeout=60)
        assert out.returncode == 0, out.stderr


def test_caps_are_decided_at_submission(fuzz_svc):
    """Each cost beyond a cap is refused before a run exists, naming the field and the
    limit; a scene's limits.* cannot raise the service's."""
    c = fuzz_svc.client
    cases = [
        ({"integrator.courant": 1e-12, "end_time": 0.05}, "end_time", "limits.max_steps = 50000000"),
        ({"limits.max_steps": 10**18, "integrator.courant": 1e-9, "end_time": 0.05}, "end_time",
         "limits.max_steps = 50000000"),  # the scene asked for more: the service's cap holds
        ({"geometry.channel_length": 1e4, "end_time": 0.01}, "geometry", "bottom particles"),
        ({"geometry.kind": "block", "end_time": 0.01}, "geometry.kind", "has no gate"),
        ({"limits.max_particles": 100, "end_time": 0.01}, "geometry", "limits.max_particles = 100"),
        ({"limits.max_memory": 100_000, "end_time": 0.01}, "geometry", "limits.max_memory"),
        # a long channel (the grid reaches only geometry.grid_top vertically: a tall top costs no cells)
        ({"geometry.channel_length": 60.0, "end_time": 0.01}, "geometry", "limits.max_grid_cells = 50000"),
    ]
    for overrides, field, words in cases:
        with pytest.raises(ProtocolError) as exc:
            c.submit("paper_collapse", overrides)
        assert exc.value.error == "invalid_scene" and exc.value.field == field, (overrides, exc.value)
        assert words in exc.value.reason, (overrides, exc.value.reason)
    limits = c.info()["limits"]
    assert {"max_steps", "max_memory", "min_step", "max_step", "retain_runs", "max_reply_bytes"} <= set(limits)


def test_cancel_stops_a_run_that_never_reaches_a_frame(tmp_path):
    """A run whose next frame is 9e6 steps away (minutes) is cancelled between two
    engine calls: it ends within CANCEL_BOUND_S of the cancel, recordings finished."""
    svc = ServiceProcess(tmp_path, workers=1)
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    try:
        wait_final(svc.client, svc.client.submit("paper_collapse", {"end_time": 0.02})["run_id"])  # compiled
        rid = svc.client.submit("paper_collapse", RUNAWAY)["run_id"]
        statuses.wait(lambda it: "running" in statuses_of(it, rid), 60, "running")
        wait_until(lambda: svc.client.status(rid)["step"] > 100, 60, "steps between frames (the heartbeat)")
        t0 = time.monotonic()
        assert svc.client.cancel(rid)["cancelled"] is True
        statuses.wait(lambda it: "cancelled" in statuses_of(it, rid), 10, "cancelled")
        took = time.monotonic() - t0
    finally:
        statuses.close()
        assert svc.close() == 0
    m = metrics_file(svc, rid)
    print(f"\ncancel of a run between frames took {took:.3f} s (load {os.getloadavg()[0]:.1f}); "
          f"longest engine call {m['longest_engine_call_s'] * 1e3:.1f} ms")
    assert took < CANCEL_BOUND_S
    assert m["status"] == "cancelled" and m["longest_engine_call_s"] < 0.5 and m["time"] < 500.0
    d = svc.run_dir(rid)
    for rec in (read_mcap(d / "run.mcap"), read_rrd(d / "run.rrd")):
        assert rec.complete and rec.end["status"] == "cancelled"
    _verify_rrd(d / "run.rrd", tmp_path)


def test_sigterm_ends_runaway_runs_and_a_stuck_cosim_step_within_the_bound(tmp_path):
    """Two runaway runs fill two workers and a co-simulation step of 3.75e7 steps holds
    the third: SIGTERM ends the process within SHUTDOWN_BOUND_S, status 0, every
    recording finished (rerun rrd verify), the step answered shutting_down."""
    svc = ServiceProcess(tmp_path, workers=3)
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    try:
        runaway = [svc.client.submit("paper_collapse", RUNAWAY)["run_id"] for _ in range(2)]
        body = {"scene": "paper_collapse", "mode": "cosim", "overrides": {"integrator.courant": 1e-4, "end_time": 0.01}}
        cosim = json.loads(ask_raw(svc.session, KEYS.submit, json.dumps(body).encode())[0].ok.payload.to_bytes())
        cid = cosim["run_id"]
        statuses.wait(lambda it: all("running" in statuses_of(it, r) for r in runaway + [cid]), 60, "all running")
        step = svc.session.get(KEYS.run(cid, "step"), payload=json.dumps({"time": 0.0, "h": 1.0}), timeout=60)
        for rid in runaway + [cid]:
            wait_until(lambda: svc.client.status(rid)["step"] > 100, 60, f"{rid} stepping")
    finally:
        statuses.close()
    t0 = time.monotonic()
    svc.proc.send_signal(signal.SIGTERM)
    code = svc.proc.wait(SHUTDOWN_BOUND_S + 20)
    took = time.monotonic() - t0
    replies = list(step)
    svc.session.close()
    print(f"\nSIGTERM with 2 runaway runs and a stuck co-simulation step: exit in {took:.2f} s "
          f"(load {os.getloadavg()[0]:.1f})")
    assert code == 0 and took < SHUTDOWN_BOUND_S, svc.log_path.read_text()[-3000:]
    assert len(replies) == 1 and json.loads(replies[0].err.payload.to_bytes())["error"] == "shutting_down"
    for rid in runaway + [cid]:
        assert metrics_file(svc, rid)["status"] == "interrupted"
        d = svc.run_dir(rid)
        for rec in (read_mcap(d / "run.mcap"), read_rrd(d / "run.rrd")):
            assert rec.complete and rec.end["status"] == "interrupted", (rid, rec.stopped_reason)
        _verify_rrd(d / "run.rrd", tmp_path)


#: submit + cancel pairs of the memory test, and the RSS they may add [MiB]: before
#: retention each run kept 110-141 kB (issue 19), i.e. 33-42 MiB for 300; measured
#: with retention: +4 to +18 MiB for 400 pairs after a 50-pair warm-up (allocator and
#: zenoh buffers still settling), hence the longer warm-up and the bound at about half
#: the old growth
SUBMIT_CANCEL = 300
SUBMIT_CANCEL_WARMUP = 150
SUBMIT_CANCEL_RSS_MIB = 16


def test_finished_runs_leave_memory_after_the_retention_count(tmp_path):
    retain = 20
    svc = ServiceProcess(tmp_path, workers=1, args=["--retain-runs", str(retain)])
    statuses = Collector(svc.session, KEYS.run("*", "status"), status_json)
    try:
        held = svc.client.submit("paper_collapse", HELD)["run_id"]  # the worker is busy: the rest queue
        statuses.wait(lambda it: "running" in statuses_of(it, held), 60, "held running")
        statuses.close()

        def submit_cancel(n):
            ids = []
            for _ in range(n):
                rid = svc.client.submit("paper_collapse", TINY)["run_id"]
                assert svc.client.cancel(rid)["status"] == "cancelled"
                ids.append(rid)
            return ids

        first = submit_cancel(SUBMIT_CANCEL_WARMUP)  # warm-up: retention reached, allocator and zenoh buffers
        rss0 = rss_mib(svc.proc.pid)
        submit_cancel(SUBMIT_CANCEL)
        growth = rss_mib(svc.proc.pid) - rss0
        listed = svc.client.runs()
        assert len(listed["runs"]) == retain + 1 and not listed["more"]  # the held run and the newest 20
        old = svc.client.status(first[0])  # forgotten, read back from its directory
        assert old["status"] == "cancelled" and old["run_id"] == first[0]
        assert svc.client.cancel(first[0])["cancelled"] is False  # ended: nothing to cancel
        svc.client.cancel(held)
    finally:
        assert svc.close() == 0
    print(f"\n{SUBMIT_CANCEL} submit + cancel: RSS +{growth:.1f} MiB (load {os.getloadavg()[0]:.1f})")
    assert growth < SUBMIT_CANCEL_RSS_MIB


def test_a_vanished_or_replaced_recordings_directory_is_storage_unavailable(tmp_path):
    svc = ServiceProcess(tmp_path, workers=1)
    aside = tmp_path / "recordings.aside"
    try:
        svc.recordings.rename(aside)
        for situation in ("gone", "replaced"):
            if situation == "replaced":
                svc.recordings.mkdir()  # an empty directory where the service's was: no lock, no runs
            with pytest.raises(ProtocolError) as exc:
                svc.client.submit("paper_collapse", TINY)
            assert exc.value.error == "storage_unavailable" and situation in exc.value.reason
            assert list(svc.recordings.iterdir()) == [] if svc.recordings.exists() else True
        svc.recordings.rmdir()
        aside.rename(svc.recordings)
        assert wait_final(svc.client, svc.client.submit("paper_collapse", TINY)["run_id"])["status"] == "done"
    finally:
        if aside.exists():
            if svc.recordings.exists():
                svc.recordings.rmdir()
            aside.rename(svc.recordings)
        assert svc.close() == 0


# -- the same, without a service: the pieces the service relies on ------------------------


def test_chunked_advance_is_the_same_run_in_bounded_calls():
    """Advancing in calls of a few steps gives bit-identical state to one call (the
    engine's loop state lives in the Simulation); a stop request is seen between calls."""
    from sph_service.assembly import build_simulation
    from sph_service.runner import ChunkedAdvance
    from sph_service.scene import load_scene

    scene = load_scene("paper_collapse", {"end_time": 0.02})
    one, chunked = build_simulation(scene), build_simulation(scene)
    one.advance_to(0.02)
    adv = ChunkedAdvance(chunked, chunk_seconds=1e-5)  # far below one step: the step count stays small
    assert adv(0.02) is True
    assert adv.calls > 10 and chunked.step == one.step
    assert np.array_equal(one.x, chunked.x) and np.array_equal(one.v, chunked.v) and one.time == chunked.time
    seen = []
    stopper = ChunkedAdvance(build_simulation(scene), should_stop=lambda: len(seen) >= 3,
                             on_chunk=lambda sim: seen.append(sim.step))
    assert stopper(0.02) is False and len(seen) == 3 and stopper.sim.time < 0.02


def test_the_step_cap_fails_a_run_that_makes_more_steps():
    from sph_service.runner import run_scene
    from sph_service.scene import load_scene

    res = run_scene(load_scene("paper_collapse", {"end_time": 0.02}), max_steps=50)
    assert res.status == "failed" and "limits.max_steps = 50" in res.reason and res.metrics["steps"] == 50


GEOMETRY_VARIANTS = [
    ({}, None), ({"geometry.kind": "tank"}, None), ({"geometry.channel_length": 0.5}, None),
    ({"geometry.gate_position": 0.3, "geometry.channel_length": 0.5}, None),
    ({"geometry.kind": "block"}, "geometry.kind"),  # the raw "'gate' is not in list" of issue 19
    ({"geometry.kind": "cluster"}, "geometry.kind"),
    ({"geometry.gate_position": 0.9}, "geometry.gate_position"),
    ({"geometry.gate_position": 0.05}, "geometry.gate_position"),
    ({"geometry.kind": "block", "effects": ["gravity", "pressure", "mirror_walls", "bottom_particles"],
      "gate": None, "relaxation": None, "dissipation": None}, None),
    ({"geometry.kind": "cluster", "effects": ["pressure"], "gravity": None, "gate": None, "relaxation": None,
      "dissipation": None, "mirror_walls": None, "bottom_particles": None}, None),
]  # fmt: skip


@pytest.mark.parametrize("overrides, refused_field", GEOMETRY_VARIANTS)
def test_a_geometry_accepted_at_submission_builds(overrides, refused_field):
    """check_geometry (submission) and build_layout (run) agree: what one accepts the
    other lays out with the same sizes, what one refuses the other refuses alike."""
    import tomllib

    from sph_service.assembly.geometry import build_layout, check_geometry
    from sph_service.scene import configs_dir, load_scene

    table = tomllib.loads((configs_dir() / "paper_collapse.toml").read_text())
    plain = {k: v for k, v in overrides.items() if v is not None and "." not in k}
    for k in [k for k, v in overrides.items() if v is None]:
        table.pop(k, None)
    table.update(plain)
    scene = load_scene(table, {k: v for k, v in overrides.items() if "." in k})
    if refused_field is not None:
        for fn in (check_geometry, build_layout):
            with pytest.raises(ValueError) as exc:
                fn(scene)
            assert str(exc.value).startswith(refused_field + ":")
        return
    plan, lay = check_geometry(scene), build_layout(scene)
    assert plan.grains == lay.x.shape[0] and plan.walls == tuple(w[0] for w in lay.walls)
    assert plan.bottom == (0 if lay.bottom is None else lay.bottom.shape[0])
    assert np.allclose(plan.domain_hi, lay.domain_hi) and np.allclose(plan.domain_lo, lay.domain_lo)


@pytest.mark.parametrize("name", ["paper_collapse", "collapse_3d", "column_1d", "paper_hydrostatic"])
def test_the_memory_estimate_covers_the_allocation(name):
    """estimate_cost's array part is at least what Simulation allocates and at most 5 %
    (plus FIXED_BYTES, the small arrays) above it (the rest of the estimate: frames in
    flight and the build's temporaries, stated in cost.py); measured: 1-2 % below
    before FIXED_BYTES."""
    from sph_service.assembly import build_simulation
    from sph_service.assembly.cost import (
        BUILD_BYTES_PER_GRAIN, FIXED_BYTES, FRAMES_IN_FLIGHT, allocated_bytes, estimate_cost,
    )  # fmt: skip
    from sph_service.scene import load_scene

    scene = load_scene(name)
    cost, sim = estimate_cost(scene), build_simulation(scene)
    extra = FRAMES_IN_FLIGHT * sim.n * (2 * sim.dim * 4 + 12) + sim.n * BUILD_BYTES_PER_GRAIN
    # the step's compact arrays start narrow and grow with the list's longest row, up to
    # its row capacity (pairs.compact_arrays): the estimate counts them that wide
    compact = (sim._near, sim._nbr_f, sim._nbr_w)
    widest = sum(sim._nbr.shape[0] * sim._nbr.shape[1] * c.itemsize for c in compact if c.shape != (0, 0))
    arrays = allocated_bytes(sim) - sum(c.nbytes for c in compact) + widest
    assert arrays <= cost.memory_bytes - extra <= 1.05 * arrays + FIXED_BYTES, (cost, arrays)
    assert cost.particles == sim.n + sim.bx.shape[0] and cost.grid_cells == sim.grid.n_cells


@pytest.mark.parametrize("overrides, words", [
    (["end_time=[1,"], "is not a TOML value"),
    (["end_time=0.1\nname=\"x\""], "line break"),
    (["material.density=1", "material.density=2"], "overridden twice"),
    ({"material": {"density": 1.0}, "material.density": 2.0}, "both as a dotted key and inside its table"),
    ({"end_time\n": 1.0}, "line break"),
    ({"end_time": None}, "null is not a TOML value"),
    (["name=two words"], "is not a TOML value"),
])  # fmt: skip
def test_overrides_that_are_not_plain_toml_values_are_refused(overrides, words):
    from sph_service.scene import SceneError, load_scene

    with pytest.raises(SceneError) as exc:
        load_scene("paper_collapse", overrides)
    assert words in str(exc.value)
    assert load_scene("paper_collapse", ["kernel.kind=lucy"]).kernel.kind == "lucy"  # a bare word is a string


def test_a_scene_can_lower_the_service_limits_never_raise_them():
    from sph_service.scene import load_scene
    from sph_service.service.limits import effective_limits
    from sph_service.service.server import ServiceOptions

    o = ServiceOptions(max_particles=1000, max_steps=10**6, max_memory=2**30, max_run_seconds=60.0)
    up = effective_limits(o, load_scene("paper_collapse", {"limits.max_particles": 10**6, "limits.max_steps": 10**9,
                                                          "limits.max_memory": 2**40, "limits.max_run_seconds": 1e6}))
    assert up == {"max_particles": 1000, "max_steps": 10**6, "max_memory": 2**30, "max_run_seconds": 60.0}
    down = effective_limits(o, load_scene("paper_collapse", {"limits.max_particles": 500, "limits.max_run_seconds": 5.0}))
    assert down["max_particles"] == 500 and down["max_run_seconds"] == 5.0


def test_status_and_results_bodies_are_bounded():
    from sph_service.service.runs import MAX_REPLY_BYTES, MAX_REPLY_LIST, bounded

    body = {"run_id": "x", "metrics": {"surface_profile": list(range(625_000)), "steps": 3},
            "run_info": {"walls": [{"a": "b" * 100}] * 200}}
    out = bounded(body)
    assert "elided" in out["metrics"]["surface_profile"] and out["metrics"]["steps"] == 3
    assert len(json.dumps(out)) <= MAX_REPLY_BYTES and len(out["run_info"]["walls"]) == 200 <= MAX_REPLY_LIST
    huge = {"metrics": {f"k{i}": "v" * 200 for i in range(1000)}}
    assert len(json.dumps(bounded(huge))) <= MAX_REPLY_BYTES


