"""Status-query latency of the service while its pool is saturated; prints JSON.

Starts ``sph-service serve`` (``--workers 2``) on a free loopback port, fills the pool
and its queue with runs of the paper's collapse, then times ``runs/<id>/status``
queries one after another from a client session, and reports the median and the
99th percentile (the target: p99 under 100 ms). The pool is checked to be still
saturated when the last query returns.

    python benchmarks/load.py                        # 1,000 queries
    python benchmarks/load.py --queries 200 --workers 2 --runs 6
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from sph_service.protocol import Client, Keys, wait_for_service, zenoh_config  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def open_when_listening(endpoint: str, proc: subprocess.Popen, timeout: float) -> zenoh.Session:
    """A client session, once the service (starting in ``proc``) accepts connections."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(zenoh_config(mode="client", connect=[endpoint]))
        except zenoh.ZError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the service did not start listening on {endpoint}") from None


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile, nearest rank."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, int(round(q / 100 * len(ordered) + 0.5)) - 1))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--queries", type=int, default=1000, help="status queries timed (default 1000)")
    p.add_argument("--workers", type=int, default=2, help="the service's pool (default 2)")
    p.add_argument("--runs", type=int, default=0, help="runs submitted to saturate it (default 3 x workers)")
    p.add_argument("--end-time", type=float, default=3.6, help="simulated end time of each run [s]")
    p.add_argument("--workdir", type=Path, default=None, help="where the service writes (default: a temp dir)")
    args = p.parse_args(argv)
    work = args.workdir or Path(tempfile.mkdtemp(prefix="sph-load-"))
    work.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with open(work / "service.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "sph_service.service", "--listen", endpoint,
                                 "--recordings", str(work / "recordings"), "--workers", str(args.workers)],
                                stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=env, cwd=work)
    keys = Keys("sph")
    try:
        with open_when_listening(endpoint, proc, 60) as session:
            if not wait_for_service(session, keys, 60):
                raise SystemExit(f"the service did not come up; see {work / 'service.log'}")
            client = Client(session, keys, timeout=30)
            n_runs = args.runs or 3 * args.workers
            ids = [client.submit("paper_collapse", {"end_time": args.end_time})["run_id"] for _ in range(n_runs)]
            deadline = time.monotonic() + 120
            while client.info()["runs"]["running"] < args.workers:  # until the pool is full
                if time.monotonic() > deadline:
                    raise SystemExit("the pool never filled")
            target = ids[0]
            latencies = []
            for _ in range(args.queries):
                t0 = time.perf_counter()
                client.status(target)
                latencies.append((time.perf_counter() - t0) * 1e3)
            counts = client.info()["runs"]
            for rid in ids:
                client.cancel(rid)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(120)
    result = {
        "status_latency_ms": {"n": len(latencies), "median": statistics.median(latencies),
                              "p90": percentile(latencies, 90), "p99": percentile(latencies, 99),
                              "max": max(latencies)},
        "target_p99_ms": 100.0,
        "saturated": counts["running"] == args.workers,
        "runs_at_end": counts,
        "workers": args.workers,
        "runs_submitted": n_runs,
        "machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], "python": platform.python_version()},
    }  # fmt: skip
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
