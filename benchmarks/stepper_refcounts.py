"""Reference-count calls in the compiled time loop: NRT_incref / NRT_decref calls in the
optimised LLVM of a fresh (uncached) compilation of the serial stepper (issue 14: the
composed hooks must not add any; engine/hooks.py).

    python benchmarks/stepper_refcounts.py [--scene column_1d|collapse] [--out FILE]
    python benchmarks/stepper_refcounts.py --ref 6df44f4     # also the reference commit

A static count over the time loop's function (its entry copies of the arguments
included), not a per-step count: compare checkouts with it, and time with
benchmarks/step_cost.py. Each side runs in its own process (PYTHONPATH at its tree),
compiles for ~10-60 s; prints and writes JSON with run_metadata.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: run with PYTHONPATH at the tree under test: prints the counts as JSON
CHILD = """
import json, re, sys
from sph_service.threads import configure_threads
configure_threads()
import numba
from sph_service.engine import stepper as st
import sph_service.engine.simulation as simmod
from tests._scenes import sim_of
CASES = {"column_1d": ("column_1d", dict(geometry__layers=8, geometry__jitter=0.2)),
         "collapse": ("paper_collapse", dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15,
                                             geometry__channel_length=0.2, gate__open_time=0.01))}
name, kw = CASES[sys.argv[1]]
sim = sim_of(name, **kw)
cap = {}
orig = st.make_stepper
def serial(spec, parallel=True):
    disp = orig(spec, False)
    def rec(*args):
        cap["args"], cap["disp"] = args, disp
        return disp(*args)
    return rec
simmod.st.make_stepper = serial
sim.advance_to(1e-4, max_steps=2)
fresh = numba.njit(fastmath=False, nogil=True)(cap["disp"].py_func)
fresh(*cap["args"])
ir = fresh.inspect_llvm(fresh.signatures[0])
out = {"incref": 0, "decref": 0}
for chunk in re.split(r"\\n(?=define )", ir):
    head = chunk.split("\\n", 1)[0]
    if head.startswith("define") and "@_ZN7cpython" not in head and "@cfunc." not in head:
        for k in out:
            out[k] += len(re.findall(rf"call void @NRT_{k}\\(", chunk))
print(json.dumps(out))
"""


def count(tree: str, scene: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env["PYTHONPATH"] = tree
    out = subprocess.run([sys.executable, "-c", CHILD, scene], cwd=tree, env=env, capture_output=True, text=True,
                         check=True)  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="column_1d", choices=("column_1d", "collapse"))
    ap.add_argument("--ref", help="reference commit (checked out under /tmp by benchmarks/_ab.py)")
    ap.add_argument("--out", help="JSON file to write")
    args = ap.parse_args(argv)
    sys.path.insert(0, HERE)
    from benchmarks._ab import trees_and_metadata, write_result

    meta, trees = trees_and_metadata(HERE, args.ref, sys.argv if argv is None else ["benchmarks/stepper_refcounts.py", *argv])
    res = {"scene": args.scene, "nrt_calls": {k: count(t, args.scene) for k, t in trees.items()}}
    if args.ref:
        res["ref"] = args.ref
    return write_result(res, meta, args.out)


if __name__ == "__main__":
    main()
