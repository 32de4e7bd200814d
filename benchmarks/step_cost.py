"""The time loop's fixed cost per step: an 8-grain 1D column (gravity, pressure,
dissipation, bottom row, relaxation; the serial twin), where the passes cost little and
what the loop does around them shows (issue 14: composed hooks must not add to it).

    python benchmarks/step_cost.py                        # this checkout
    python benchmarks/step_cost.py --ref 6df44f4 [--rounds 4] [--steps 20000] [--out FILE]

One round: a fresh process per side (ref, new, new, ref, ... alternately, so that a load
change hits both alike; own NUMBA_CACHE_DIR each), 200 steps to warm, then the best of 5
calls of ``--steps`` steps each, in ns per step. Prints and writes JSON (run_metadata:
commit, machine, load at start and end): each side's best over the rounds and the ratio
new / ref. Quote it from an idle machine only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: run in a subprocess with PYTHONPATH at the tree under test; prints ns per step
CHILD = """
import json, sys, time
from sph_service.threads import configure_threads
configure_threads()
from tests._scenes import sim_of
sim = sim_of("column_1d", geometry__layers=8, geometry__jitter=0.2)
sim.advance_to(1e3, max_steps=200)
best = 1e9
for _ in range(5):
    s0 = sim.step
    t0 = time.perf_counter()
    sim.advance_to(1e3, max_steps=int(sys.argv[1]))
    best = min(best, (time.perf_counter() - t0) / (sim.step - s0))
print(json.dumps({"ns_per_step": best * 1e9, "parallel_twin": bool(sim.parallel)}))
"""


def run_side(tree: str, steps: int, cache: str) -> float:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env.update(PYTHONPATH=tree, NUMBA_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", CHILD, str(steps)], cwd=tree, env=env, capture_output=True, text=True,
                         check=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])["ns_per_step"]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", help="reference commit (checked out under /tmp by benchmarks/_ab.py)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--out", help="JSON file to write")
    args = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    from benchmarks._ab import alternate, trees_and_metadata, write_result

    meta, sides = trees_and_metadata(HERE, args.ref, sys.argv if argv is None else ["benchmarks/step_cost.py", *argv])
    caches = {k: tempfile.mkdtemp(prefix=f"numba_step_cost_{k}_") for k in sides}
    runs = alternate(sides, args.rounds, lambda k: run_side(sides[k], args.steps, caches[k]))  # ns per step
    res = {"scene": "column_1d, 8 layers, jitter 0.2 (serial twin)", "steps": args.steps, "runs_ns_per_step": runs,
           "best_ns_per_step": {k: min(v) for k, v in runs.items()}}  # fmt: skip
    if args.ref:
        res["ref"] = args.ref
        res["new_over_ref"] = res["best_ns_per_step"]["new"] / res["best_ns_per_step"]["ref"]
    return write_result(res, meta, args.out)


if __name__ == "__main__":
    main()
