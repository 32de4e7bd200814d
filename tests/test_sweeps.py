"""Parameter sweeps on dask.distributed (issue 16): the sweep file, its cases and keys,
a run on a LocalCluster with resume, a refused and a diverging case, and a worker killed
mid-case. The scene is column_1d (20 grains, its structure compiled once per machine)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from sph_service.sweeps.cases import expand, points
from sph_service.sweeps.spec import SweepError, load_sweep, parse_sweep
from sph_service.sweeps.table import read_table

ROOT = Path(__file__).resolve().parents[1]
BASE = {"name": "t", "base": "column_1d", "set": {"end_time": 0.02}}


def _sweep(**kw):
    return parse_sweep({**BASE, **kw})


@pytest.mark.parametrize("bad, field", [
    ({"vary": [{"key": "dissipation.mu", "values": []}]}, "vary.0.values"),
    ({"vary": [{"key": "a..b", "values": [1]}]}, "vary.0.key"),
    ({"vary": [{"key": "x.a", "values": [1, 2], "group": "g"}, {"key": "x.b", "values": [1], "group": "g"}]},
     "vary.1.values: group 'g'"),
    ({"vary": [{"key": "x.a", "values": [1]}, {"key": "x.a", "values": [2]}]}, "vary.1.key"),
    ({"ensemble": {"seeds": [1, 1]}}, "ensemble.seeds"),
    ({"vary": [{"key": "x.a", "values": [float("nan")]}]}, "vary.0.values.0"),
    ({"colect": {}}, "colect"),
    ({"task": "not a task"}, "task"),
    ({"execution": {"retries": -1}}, "execution.retries"),
])  # fmt: skip
def test_bad_sweep_files_name_the_field(bad, field):
    with pytest.raises(SweepError) as e:
        _sweep(**bad)
    assert field in str(e.value)


def test_grid_zip_and_ensemble_expand():
    sw = _sweep(vary=[{"key": "dissipation.mu", "values": [0.01, 0.1, 1.0]},
                      {"key": "material.sound_speed", "values": [60.0, 80.0], "group": "c"},
                      {"key": "material.density", "values": [2600.0, 2500.0], "group": "c"}],
                ensemble={"seeds": [0, 1]})  # fmt: skip
    pts = points(sw)
    assert len(pts) == 3 * 2 and sw.n_points() == 6
    assert {(p["material.sound_speed"], p["material.density"]) for p in pts} == {(60.0, 2600.0), (80.0, 2500.0)}
    cases = expand(sw, code="A")
    assert len(cases) == 12 and len({c.key for c in cases}) == 12
    assert {c.params["seed"] for c in cases} == {0, 1}
    assert cases[0].payload["overrides"]["geometry.seed"] == 0
    assert [c.key for c in expand(sw, code="A")] == [c.key for c in cases]  # deterministic
    assert not {c.key for c in expand(sw, code="B")} & {c.key for c in cases}  # code version in the key


def test_a_varied_field_without_effect_is_refused():
    """composite is the only kernel with a composite derivative: a grid over it on a
    wendland kernel resolves to one scene twice -- a mistake in the sweep, named."""
    sw = _sweep(set={"end_time": 0.01, "kernel.kind": "wendland_c2"},
                vary=[{"key": "kernel.derivative", "values": ["composite", "analytic"]}])  # fmt: skip
    with pytest.raises(SweepError, match="same scene"):
        expand(sw, code="A")


def test_shipped_sweep_files_validate():
    files = sorted((ROOT / "configs" / "sweeps").glob("*.toml"))
    assert files
    for f in files:
        sw = load_sweep(f)
        cases = expand(sw, code="x")
        assert cases and not any(c.payload["refused"] for c in cases), f.name


@pytest.fixture(scope="module")
def client(dask_client):
    return dask_client  # the session's LocalCluster (conftest.py)


def test_sweep_runs_resumes_and_reruns_on_a_new_code_version(tmp_path, client):
    from sph_service.sweeps.cli import run_sweep

    sw = _sweep(vary=[{"key": "limits.density_bound", "values": [3.0, 1.0001, -1.0]}], collect={"recordings": True})
    cases = expand(sw, code="A")
    run = run_sweep(sw, cases, tmp_path, "A", client=client, progress=False)
    by = {r["limits.density_bound"]: r for r in run.rows}
    assert [r["case"] for r in run.rows] == [0, 1, 2]
    assert by[3.0]["status"] == "done" and by[3.0]["time"] == pytest.approx(0.02, rel=1e-9)
    assert by[1.0001]["status"] == "failed" and "divergence bound" in by[1.0001]["reason"]
    assert by[-1.0]["status"] == "refused" and "limits.density_bound" in by[-1.0]["reason"]
    assert run.counts == {"done": 1, "running": 0, "failed": 2, "total": 3}
    case0 = tmp_path / "cases" / cases[0].key
    assert {"result.json", "metrics.json", "scene.toml", "state.npz", "recording.mcap"} <= {p.name for p in case0.iterdir()}
    rows = read_table(run.table)
    assert [r["case"] for r in rows] == [0, 1, 2] and read_table(tmp_path / "table.json")[1]["status"] == "failed"
    assert (tmp_path / "summary.png").stat().st_size > 0
    mtime = (case0 / "result.json").stat().st_mtime_ns
    again = run_sweep(sw, expand(sw, code="A"), tmp_path, "A", client=client, progress=False)
    assert again.skipped == 3 and again.submitted == 0 and (case0 / "result.json").stat().st_mtime_ns == mtime
    assert [r["status"] for r in again.rows] == ["done", "failed", "refused"]
    new = run_sweep(sw, expand(sw, code="B"), tmp_path, "B", client=client, progress=False)
    assert new.skipped == 0 and new.submitted == 3 and len(list((tmp_path / "cases").iterdir())) == 6


def test_a_worker_killed_mid_case_is_retried_and_every_case_is_one_row(tmp_path, client):
    """SIGKILL the worker process running case mu = 0.1 once its start marker exists: the
    nanny restarts a worker, the scheduler reruns the case (retries), the table has each
    case exactly once and the killed case's second attempt ran in another process."""
    from sph_service.sweeps.execute import run_cases
    from sph_service.sweeps.store import CaseStore

    sw = _sweep(vary=[{"key": "dissipation.mu", "values": [0.01, 0.1, 1.0]}], options={"hold": 0.1},
                task="tests._sweep_tasks:hold_first_attempt")  # fmt: skip
    cases = expand(sw, code="A")
    held = cases[1]
    out: dict = {}
    th = threading.Thread(target=lambda: out.update(run=run_cases(cases, tmp_path, sw.task, client=client,
                                                                  retries=2, progress=False)))  # fmt: skip
    th.start()
    store = CaseStore(tmp_path)
    deadline = time.monotonic() + 60.0
    while not store.attempts(held.key):  # the start marker: the case is running on a worker
        assert time.monotonic() < deadline, "case never started"
        time.sleep(0.02)
    killed = store.attempts(held.key)[0]
    os.kill(killed, signal.SIGKILL)
    th.join(timeout=120.0)
    assert not th.is_alive()
    rows = out["run"].rows
    assert [r["case"] for r in rows] == [0, 1, 2] and all(r["status"] == "done" for r in rows)
    assert rows[1]["attempts"] == 2 and rows[1]["worker_pid"] != killed
    assert killed in store.attempts(held.key)


def test_a_case_past_its_wall_clock_limit_is_a_timeout_row_and_runs_again(tmp_path, client):
    """execution.case_timeout: a case that needs far longer than its limit (100 s of
    column_1d: ~10^6 steps, minutes; the limit 1.5 s) stops between two engine calls
    and is a row with status 'timeout'; the next run of the sweep runs it again rather
    than resuming the stopped row."""
    from sph_service.sweeps.cli import run_sweep

    sw = _sweep(set={"end_time": 100.0}, execution={"case_timeout": 1.5})
    run = run_sweep(sw, expand(sw, code="A"), tmp_path, "A", client=client, progress=False)
    (row,) = run.rows
    assert row["status"] == "timeout" and "1.5 s" in row["reason"] and "execution.case_timeout" in row["reason"]
    # t reached may be 0 when the limit passes during a cold compile on the worker
    assert 0 <= row["time"] < 100.0 and row["case_wall_s"] >= 1.5
    again = run_sweep(sw, expand(sw, code="A"), tmp_path, "A", client=client, progress=False)
    assert again.skipped == 0 and again.submitted == 1 and again.rows[0]["status"] == "timeout"


@pytest.mark.parametrize("bad, field", [
    ({"set": {"end_time": 100.0}}, "sweep.end_time"),  # ~10^6 steps, the service allows 10^4
    ({"vary": [{"key": "geometry.layers", "values": [20, 5000]}]}, "sweep.geometry"),
])  # fmt: skip
def test_a_remote_sweep_is_held_to_the_services_limits(tmp_path, bad, field):
    """A sweep over zenoh cannot lift a service limit: a case beyond max_steps or
    max_particles refuses the whole sweep (no case runs), naming the case and the field."""
    from sph_service.protocol import ProtocolError
    from sph_service.service.options import ServiceOptions
    from sph_service.service.sweeps import SweepRuns

    opts = ServiceOptions(max_steps=10_000, max_particles=1000)
    runs = SweepRuns(None, "sph", tmp_path, client_factory=lambda: pytest.fail("no case may run"), options=opts)
    with pytest.raises(ProtocolError) as err:
        runs.submit({"sweep": {**BASE, **bad}})
    assert err.value.field == field and err.value.reason.startswith("case ")
    assert not (tmp_path / "sweeps").exists()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_sweep_submitted_over_zenoh_runs_on_the_services_dask_client(tmp_path, client):
    """<prefix>/sweeps/submit -> status published until done -> results: every case once;
    a path as base and an unknown field are refused with the field named."""
    import json

    import zenoh

    from sph_service.protocol import decode_body, zenoh_config
    from sph_service.service.sweeps import SweepRuns

    ep = f"tcp/127.0.0.1:{_free_port()}"
    srv = zenoh.open(zenoh_config(listen=[ep]))
    cli = zenoh.open(zenoh_config(connect=[ep]))
    runs = SweepRuns(srv, "sph", tmp_path, client_factory=lambda: (client, None))
    decl = [srv.declare_queryable(k, h) for k, h in runs.handlers().items()]
    states = []
    done = threading.Event()

    def on_status(sample):
        body = json.loads(sample.payload.to_bytes())
        states.append(body["state"])
        if body["state"] in ("done", "failed", "cancelled"):
            done.set()

    sub = cli.declare_subscriber("sph/sweeps/*/status", on_status)
    try:
        def ask(key, body):
            replies = list(cli.get(key, payload=json.dumps(body), timeout=10.0))
            assert len(replies) == 1
            r = replies[0]
            return (decode_body(r.ok.payload.to_bytes()), None) if r.ok else (None, json.loads(r.err.payload.to_bytes()))

        # the client's session learns of the queryables a moment after it connects: until
        # then a get has no replies at once (not an error); wait for the first reply
        deadline = time.monotonic() + 30.0
        while not list(cli.get("sph/sweeps/submit", payload=b"{}", timeout=10.0)):
            assert time.monotonic() < deadline, "the sweep queryables never answered"
        _, err = ask("sph/sweeps/submit", {"sweep": {**BASE, "base": "/etc/passwd.toml"}})
        assert err["error"] == "bad_request" and err["field"] == "sweep.base"
        _, err = ask("sph/sweeps/submit", {"sweep": {**BASE, "vary": [{"key": "x.y", "values": []}]}})
        assert err["field"] == "sweep.vary.0.values"
        _, err = ask("sph/sweeps/submit", {"sweep": BASE, "extra": 1})
        assert err["field"] == "extra"
        ok, _ = ask("sph/sweeps/submit", {"sweep": {**BASE, "vary": [{"key": "dissipation.mu", "values": [0.01, 0.1]}]}})
        sid = ok["sweep_id"]
        assert ok["cases"] == 2 and ok["keys"]["results"] == f"sph/sweeps/{sid}/results"
        assert done.wait(120.0), states
        status, _ = ask(ok["keys"]["status"], {})
        assert status["state"] == "done" and status["counts"]["done"] == 2
        res, _ = ask(ok["keys"]["results"], {})
        assert sorted(r["case"] for r in res["rows"]) == [0, 1] and all(r["status"] == "done" for r in res["rows"])
        assert (tmp_path / "sweeps" / sid / "table.json").is_file()
        _, err = ask("sph/sweeps/sw-000000000000/status", {})
        assert err["error"] == "not_found"
        assert states[0] in ("queued", "running") and states[-1] == "done"
    finally:
        sub.undeclare()
        for d in decl:
            d.undeclare()
        cli.close()
        srv.close()


def test_repose_angle_of_a_synthetic_heap():
    """A heap of grains on a square lattice (spacing d) with a 30 deg front flank: the
    fit over 15-85 % of its height finds 30 deg to within the lattice's steps
    (tops quantised by d over a flank of 100 d: about 1 deg)."""
    import math

    import numpy as np

    from sph_service.study.collapse import repose_angle

    d, H, x0 = 0.01, 0.5, 0.2
    t = math.tan(math.radians(30.0))
    pts = []
    for i in range(int((x0 + H / t) / d) + 1):
        x = (i + 0.5) * d
        h = H if x <= x0 else H - t * (x - x0)
        pts += [(x, (j + 0.5) * d) for j in range(max(int(h / d), 0))]
    # measured 0.003 deg (2026-12-18): the heap is built, not simulated, so the fit is
    # deterministic; bound 0.01 deg (1 deg until then)
    assert abs(repose_angle(np.array(pts), d) - 30.0) < 0.01


def test_the_same_cases_swept_into_another_folder_run_there(tmp_path, client):
    """A long-lived client (the service's) that ran a sweep's cases runs them again for a
    sweep of the same cases into another folder: each folder gets its own results
    (dask keys are per submission; the same key would hand back the first sweep's task)."""
    from sph_service.sweeps.execute import run_cases

    sw = _sweep(vary=[{"key": "dissipation.mu", "values": [0.01, 0.1]}])
    cases = expand(sw, code="A")
    first = run_cases(cases, tmp_path / "a", sw.task, client=client, progress=False)
    second = run_cases(cases, tmp_path / "b", sw.task, client=client, progress=False)
    assert first.submitted == second.submitted == 2
    assert all(r["status"] == "done" for r in first.rows + second.rows)
    for c in cases:
        assert (tmp_path / "a" / "cases" / c.key / "result.json").is_file()
        assert (tmp_path / "b" / "cases" / c.key / "result.json").is_file()
