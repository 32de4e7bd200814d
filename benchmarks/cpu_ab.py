"""CPU-time A/B of the time loop against another commit, for a shared, loaded machine:
the process's CPU time (``time.process_time``) per particle-step on one thread, which a
load that takes the core away from the process does not inflate as it does wall time
(issue 14: the composed pair hook against c3e2e9c's switches, effects/__init__.py).

    python benchmarks/cpu_ab.py --ref c3e2e9c [--rounds 3] [--out FILE]
    python benchmarks/cpu_ab.py --ref c3e2e9c --cold [--rounds 3]   # cold compile, CPU s
    python benchmarks/cpu_ab.py --ref 40e326b --scenes pysph [--steps 200]   # vs_pysph.py's tank

Scenes (benchmarks/engine.py's builders, 10^4 grains, 2D, composite kernel): the tank at
rest (``tank``: gravity, pressure, dissipation, walls, bottom row) and the collapsing
frictional column (``flow``: friction too, the list rebuilt every few steps). One
round: a fresh process per side (ref, new, new, ref, ...; each side its own
NUMBA_CACHE_DIR, compiled in its first round), numba on one thread, the best of 5
calls of ``steps`` steps. ``--scenes pysph``: instead benchmarks/vs_pysph.py's tank
(5,022 grains, Wendland C2 h = 1.3 dx, mirror walls and floor; ``continuity``, PySPH's
density, and ``summation``), from its 20th step, as vs_pysph.py times it. Prints and
writes JSON with run_metadata (load at start and
end): each side's best CPU ns per particle-step over the rounds and new / ref.

``--cold``: instead, the CPU time (user + system, ``RUSAGE_CHILDREN``) of a process
with an empty NUMBA_CACHE_DIR that imports, builds ``paper_collapse_rest`` and takes its
first step (benchmarks/engine.py's ``jit.cold``, in CPU seconds: numba's compiler runs
on one thread, so a load that takes the core away stretches its wall time only).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: run with PYTHONPATH at the tree under test: prints {scene: cpu ns per particle-step}
CHILD = """
import json, sys, time
sys.path.insert(0, "benchmarks")
from sph_service.threads import configure_threads
configure_threads()
import numba
numba.set_num_threads(1)
out = {}
steps = int(sys.argv[1])
if sys.argv[2] == "pysph":
    import vs_pysph
    scenes = [(d, lambda d=d: vs_pysph.engine_simulation(vs_pysph.problem(), d)) for d in ("continuity", "summation")]
else:
    from engine import build, start
    scenes = [(s, lambda f=f: build(10_000, 2, 0.1, None, f)) for s, f in (("tank", False), ("flow", True))]
for scene, make in scenes:
    sim = make()
    if sys.argv[2] == "pysph":
        sim.initialise()
        sim.advance_to(1e3, max_steps=20)  # (vs_pysph.engine_run's start)
    else:
        start(sim, scene == "flow")
    sim.advance_to(1e3, max_steps=2)
    best = float("inf")
    for _ in range(5):
        s0, c0 = sim.step, time.process_time()
        sim.advance_to(1e3, max_steps=steps)
        best = min(best, (time.process_time() - c0) / ((sim.step - s0) * sim.n))
    out[scene] = best * 1e9
print(json.dumps(out))
"""


#: the cold compile (benchmarks/engine.py's _JIT_CHILD): import, build, first step
COLD = """
from sph_service.threads import configure_threads
configure_threads()
from sph_service.scene.loading import load_scene
from sph_service.assembly import build_simulation
sim = build_simulation(load_scene("paper_collapse_rest"))
sim.initialise()
sim.advance_to(1.0, max_steps=1)
"""


def run_cold(tree: str) -> dict:
    import resource

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env.update(PYTHONPATH=tree, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="numba_cpu_ab_cold_"))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", COLD], cwd=tree, env=env, capture_output=True, text=True, check=True)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"cold_cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)}


def run_side(tree: str, steps: int, cache: str, scenes: str = "engine") -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env.update(PYTHONPATH=tree, NUMBA_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", CHILD, str(steps), scenes], cwd=tree, env=env, capture_output=True,
                         text=True, check=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", required=True, help="reference commit (checked out under /tmp by benchmarks/_ab.py)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--cold", action="store_true", help="the cold compile's CPU seconds instead")
    ap.add_argument("--scenes", choices=("engine", "pysph"), default="engine",
                    help="engine: the 10^4-grain tank and flow (default); pysph: vs_pysph.py's tank, both densities")
    ap.add_argument("--out", help="JSON file to write")
    args = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    from benchmarks._ab import alternate, trees_and_metadata, write_result

    meta, sides = trees_and_metadata(HERE, args.ref, sys.argv if argv is None else ["benchmarks/cpu_ab.py", *argv])
    caches = {k: tempfile.mkdtemp(prefix=f"numba_cpu_ab_{k}_") for k in sides}
    runs = alternate(sides, args.rounds, lambda k: run_cold(sides[k]) if args.cold
                     else run_side(sides[k], args.steps, caches[k], args.scenes))  # fmt: skip
    scenes = sorted(runs["new"][0])
    best = {k: {s: min(r[s] for r in v) for s in scenes} for k, v in runs.items()}
    what = ("paper_collapse_rest: import, build, first step with an empty numba cache (CPU s)" if args.cold else
            "benchmarks/vs_pysph.py's tank (5,022 grains), density continuity and summation; 1 thread"
            if args.scenes == "pysph" else
            "benchmarks/engine.py build(10_000, 2D, jitter 0.1): tank (at rest), flow (friction); 1 thread")
    res = {"scenes": what, "steps": args.steps, "ref": args.ref, "runs": runs, "best": best,
           "new_over_ref": {s: best["new"][s] / best["ref"][s] for s in scenes},
           "spread_worst_over_best": {k: {s: max(r[s] for r in v) / best[k][s] for s in scenes}
                                      for k, v in runs.items()}}  # fmt: skip
    return write_result(res, meta, args.out)


if __name__ == "__main__":
    main()
