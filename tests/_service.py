"""Shared pieces of the service tests: a real ``serve`` process on a free loopback port,
subscribers that collect what it publishes, and condition waits on its statuses.

Used by test_service.py, test_reliability.py, test_faults.py and test_service_limits.py.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import zenoh

from sph_service.observers.frame_codec import decode_frame, decode_header
from sph_service.protocol import FINAL_STATES, Client, Keys, zenoh_config
from tests._net import free_port, wait_until

REPO = Path(__file__).resolve().parent.parent
KEYS = Keys("sph")
SHORT = {"end_time": 0.1}  # paper_collapse: 6 frames 0.02 s apart, well under a second
# A run that lasts until it is stopped, whatever the machine's speed: the gate stays
# closed (the column settles and stays put, no rest criterion) until an end time of
# 1.9e7 steps (minutes here, still under the default limits.max_steps = 5e7). Tests
# that stop runs hold them with it and wait on their status events and frames.
HELD = {"end_time": 1000.0, "gate.open_time": 1000.0}
# the same, recording one frame at t = 0 and none for 9e6 steps: a run that "never reaches a frame"
RUNAWAY = {**HELD, "output.frame_interval": 500.0}
DIVERGING = {"gravity.g": [0.0, -9000.0], "integrator.courant": 1.0, "end_time": 0.1}  # leaves the domain
# 1000 frames of 3 kB, one a step: a stuck subscriber's link fills up (its receive buffer is kB)
MANY_FRAMES = {"end_time": 0.05, "output.frame_interval": 5e-5}

STUCK_SUBSCRIBER = """
import json, sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("client"))
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
never = threading.Event()
sub = session.declare_subscriber(sys.argv[2], lambda sample: never.wait())  # stuck at the first frame
print("ready", flush=True)
sys.stdin.read()
"""


class ServiceProcess:
    """``python -m sph_service.service`` on a free loopback port, its log in a file."""

    def __init__(self, root: Path, workers: int = 2, flush_interval: float = 0.2, args=(), endpoint=None,
                 recordings: Path | None = None, preexec_fn=None):
        """args: further ``serve`` options; preexec_fn: run in the child before exec
        (e.g. a resource limit)."""
        self.endpoint = endpoint or f"tcp/127.0.0.1:{free_port()}"
        self.recordings = recordings or root / "recordings"
        self.log_path = root / "service.log"
        root.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, "PYTHONPATH": str(REPO), "CI": "1"}
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "sph_service.service", "--listen", self.endpoint,
                 "--recordings", str(self.recordings), "--workers", str(workers),
                 "--flush-interval", str(flush_interval), *args],
                stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=env, cwd=root, preexec_fn=preexec_fn,
            )  # fmt: skip
        wait_until(lambda: self.proc.poll() is not None or self.event("listening"), 60, "the service to listen")
        assert self.proc.poll() is None, self.log_path.read_text()
        self.session = zenoh.open(zenoh_config(mode="client", connect=[self.endpoint]))
        self.client = Client(self.session, KEYS, timeout=30.0)

    def events(self) -> list[dict]:
        lines = self.log_path.read_text().splitlines() if self.log_path.exists() else []
        return [json.loads(line) for line in lines if line.startswith("{")]

    def event(self, name: str) -> dict | None:
        return next((e for e in self.events() if e["event"] == name), None)

    def run_dir(self, run_id: str) -> Path:
        return self.recordings / run_id

    def close(self) -> int:
        self.session.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(60)


class Collector:
    """A subscriber's samples, with a wait on a condition over them."""

    def __init__(self, session: zenoh.Session, key: str, decode):
        self.items: list = []
        self._cond = threading.Condition()
        self._decode = decode
        self.sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        item = self._decode(sample)
        with self._cond:
            self.items.append(item)
            self._cond.notify_all()

    def wait(self, predicate, timeout: float, what: str):
        with self._cond:
            if not self._cond.wait_for(lambda: predicate(self.items), timeout):
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; got {len(self.items)} samples")
            return list(self.items)

    def close(self) -> None:
        self.sub.undeclare()


def status_json(sample):
    return json.loads(sample.payload.to_bytes())


def frame_of(sample):
    data = sample.payload.to_bytes()
    return str(sample.key_expr), decode_frame(data), decode_header(data).run_id_hash


def statuses_of(items, run_id):
    return [s["status"] for s in items if s["run_id"] == run_id]


def wait_final(client: Client, run_id: str, timeout: float = 300) -> dict:  # a condition wait: a cold compile under load took > 90 s
    return wait_until(lambda: (st := client.status(run_id))["status"] in FINAL_STATES and st,
                      timeout, f"run {run_id} to end")


def metrics_file(svc: ServiceProcess, run_id: str) -> dict:
    return json.loads((svc.run_dir(run_id) / "metrics.json").read_text())


def _rerun_cli() -> str | None:
    return shutil.which("rerun", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]]))


# -- the fuzzed service of the reliability tests ------------------------------------------

TINY = {"end_time": 0.01, "geometry.layers": 2, "geometry.per_layer": 2, "geometry.channel_length": 0.1}
ERROR_CODES = {"bad_request", "unsupported_protocol", "invalid_scene", "not_found", "queue_full",
               "shutting_down", "wildcard_refused", "unavailable", "storage_unavailable"}
FUZZ_LIMITS = ["--max-end-time", "0.05", "--max-particles", "5000", "--max-frames", "10000",
               "--max-request-bytes", "65536", "--max-grid-cells", "50000"]
#: what the fuzz may add to the service's resident memory [MiB] (docs/reliability.md)
RSS_GROWTH_BOUND_MIB = 64


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def ask_raw(session, key: str, payload: bytes | None, timeout: float = 30) -> list:
    return list(session.get(key, payload=payload, timeout=timeout))
