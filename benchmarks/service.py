"""What publishing and recording cost a run: the service's observers against the bare engine.

    python benchmarks/service.py [--repeats 2] [--cases collapse,tank] [--tank-end-time 0.0667]

For each case the same scene runs in this process, alternately bare (``run_scene``
with no observer) and observed as the service observes it (MCAP + rerun recorders
flushing every 0.5 s, and the live publisher with a zenoh subscriber on loopback
receiving the frames). Prints JSON per case: wall and process CPU times of each
repeat; ``overhead_wall`` and ``overhead_cpu`` = (best observed - best bare) / best
bare; ``engine_thread_ms_per_frame``, the time the engine thread spends inside each
observer's calls, and ``overhead_engine_thread``, their sum over the best bare wall
time -- the part of the overhead that does not depend on how busy the machine is.
Numba's compilation is paid in a warm-up run first.

Cases: ``collapse``, paper_collapse as shipped (3.6 s, a frame every 0.02 s);
``tank``, paper_hydrostatic widened to 316 x 316 = 99,856 grains with 30 frames per
simulated second, for a short end time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the service runs (sph_service/service/cli.py)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numba  # noqa: E402
import zenoh  # noqa: E402

from sph_service.observers.mcap_recorder import McapRecorder  # noqa: E402
from sph_service.observers.multi import Fanout  # noqa: E402
from sph_service.observers.rerun_recorder import RerunRecorder  # noqa: E402
from sph_service.protocol import Keys, zenoh_config  # noqa: E402
from sph_service.runner import run_scene  # noqa: E402
from sph_service.scene import load_scene  # noqa: E402
from sph_service.service.publisher import FramePublisher  # noqa: E402

TANK = {"geometry.per_layer": 316, "geometry.layers": 316, "geometry.domain_height": 5.0,
        "geometry.jitter": 0.1, "limits.max_particles": 10_000_000, "output.frame_interval": 1.0 / 30.0}


def cases(tank_end_time: float) -> dict:
    return {
        "collapse": ("paper_collapse", {}),
        "tank": ("paper_hydrostatic", {**TANK, "end_time": tank_end_time}),
    }


class InCall:
    """Wraps an observer and adds up the wall time spent inside its calls (engine thread)."""

    def __init__(self, observer):
        self.observer = observer
        self.seconds = 0.0

    def __getattr__(self, name):
        method = getattr(self.observer, name)

        def timed(*args):
            t0 = time.perf_counter()
            try:
                return method(*args)
            finally:
                self.seconds += time.perf_counter() - t0

        return timed


def timed_run(scene, observers=()) -> tuple[float, float, object]:
    """(wall s, CPU s of the whole process -- engine, OpenMP, recorder and zenoh threads, result)."""
    c0, t0 = time.process_time(), time.perf_counter()
    res = run_scene(scene, observers)
    return time.perf_counter() - t0, time.process_time() - c0, res


def observed_run(scene, session, keys: Keys, out: Path, k: int):
    rid = f"bench-{scene.name}-{k}"
    parts = {
        "mcap": InCall(McapRecorder(out / f"{rid}.mcap", flush_interval_s=0.5)),
        "rerun": InCall(RerunRecorder(out / f"{rid}.rrd", recording_id=rid, flush_interval_s=0.5)),
        "publisher": InCall(FramePublisher.declare(session, keys.run(rid, "state"), keys.run(rid, "scalars"), rid)),
    }
    fan = Fanout(parts.values())
    wall, cpu, res = timed_run(scene, [fan])
    assert not fan.errors, fan.errors
    return wall, cpu, res, {k: p.seconds for k, p in parts.items()}, parts["publisher"].observer.published


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--cases", default="collapse,tank")
    p.add_argument("--tank-end-time", type=float, default=2.0 / 30.0,
                   help="simulated seconds of the tank case (default 2/30: frames at 0, 1/30, 2/30)")
    args = p.parse_args(argv)
    all_cases = cases(args.tank_end_time)
    port = 17000 + os.getpid() % 20000
    endpoint = f"tcp/127.0.0.1:{port}"
    keys = Keys("bench")
    report = {
        "machine": {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                    "platform": platform.platform(), "python": platform.python_version(),
                    "load_average_at_start": os.getloadavg()},
        "flush_interval_s": 0.5,
        "cases": [],
    }
    with zenoh.open(zenoh_config(mode="peer", listen=[endpoint])) as pub_session, \
            zenoh.open(zenoh_config(mode="client", connect=[endpoint])) as sub_session, \
            tempfile.TemporaryDirectory() as tmp:
        received: list[int] = []
        sub = sub_session.declare_subscriber(keys.run("*", "state"), lambda sample: received.append(1))
        for name in args.cases.split(","):
            scene_name, overrides = all_cases[name]
            scene = load_scene(scene_name, overrides)
            run_scene(load_scene(scene_name, {**overrides, "end_time": scene.output.frame_interval}))  # warm-up
            bare, observed, bare_cpu, observed_cpu, in_calls = [], [], [], [], []
            for k in range(args.repeats):
                wb, cb, rb = timed_run(scene)
                wo, co, ro, calls, published = observed_run(scene, pub_session, keys, Path(tmp), k)
                bare.append(wb)
                observed.append(wo)
                bare_cpu.append(cb)
                observed_cpu.append(co)
                in_calls.append(calls)
                assert rb.metrics["steps"] == ro.metrics["steps"]
            frames = rb.frames
            best_calls = {k: min(c[k] for c in in_calls) for k in in_calls[0]}
            row = {
                "case": name, "scene": scene_name, "overrides": overrides,
                "n_particles": rb.metrics["n_particles"], "steps": rb.metrics["steps"], "frames": frames,
                "frames_published": published, "bare_wall_s": bare, "observed_wall_s": observed,
                "bare_cpu_s": bare_cpu, "observed_cpu_s": observed_cpu,
                "overhead_wall": (min(observed) - min(bare)) / min(bare),
                "overhead_cpu": (min(observed_cpu) - min(bare_cpu)) / min(bare_cpu),
                "engine_thread_ms_per_frame": {k: 1e3 * v / frames for k, v in best_calls.items()},
                "overhead_engine_thread": sum(best_calls.values()) / min(bare),
            }  # fmt: skip
            report["cases"].append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
        sub.undeclare()
        report["frames_received_by_the_subscriber"] = len(received)
    report["machine"]["load_average_at_end"] = os.getloadavg()
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
