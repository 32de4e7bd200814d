"""Size effect of the lab-scale collapse (issue 12, docs/contact.md sec. 1): one variant
and aspect ratio of the lab series at a wider column, L_i = PER_LAYER d, beside the lab
series' own 40 d rows (docs/collapse/lab_series.json).

    python benchmarks/lab_size_effect.py [--variant contact] [--aspect 1] [--per-layer 80]
        [--seeds 1,2,3] [--dir runs/size_effect] [--out benchmarks/results/lab_size_effect_a1.json]
    python benchmarks/lab_size_effect.py --collect-only [--dir ...] [--out ...]

Each seed runs in its own process (numba on one thread each), as the lab series' task
does: the scene of sph_service.contact.lab_scenes.scene_toml with ``per_layer`` grains a
layer (c_s by docs/model.md eq. 25 for its height, gate, end at gate + 6 tau, the glass
preset), run by sph_service.study.collapse.lab_case into DIR/L<per_layer>_s<seed>/ (its
row in row.json; resumable: a seed with a row is not rerun; DIR is never committed).
The stored JSON holds, per size, the rows (study.lab_series.slim, each with its code
version) and their statistics, scalings and target checks (study.lab_series.aggregate,
as the series' own summary); docs/collapse.md quotes it (python -m sph_service.docs).
The cases run in plain processes, not on the sweep runner (sph_service.sweeps, as
benchmarks/lab_series.py does).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import _evidence  # first: the OpenMP wait policy before numba loads

ROOT = Path(_evidence.ROOT)
LAB = ROOT / "docs/collapse/lab_series.json"

CHILD = """
import json, os, sys, time
from pathlib import Path
from sph_service.contact.lab_scenes import scene_toml
from sph_service.study.collapse import lab_case
variant, a, seed, per_layer, case = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])
name, text, num = scene_toml(variant, a, seed, per_layer)
case.mkdir(parents=True, exist_ok=True)
(case / "scene_in.toml").write_text(text)
t0, c0 = time.time(), time.process_time()
row = lab_case({"base": str(case / "scene_in.toml"), "overrides": {}}, case)
row.update({"per_layer": per_layer, "case_wall_s": time.time() - t0, "case_cpu_s": time.process_time() - c0,
            "load_average_end": os.getloadavg()[0], "numbers": num})
(case / "row.json").write_text(json.dumps(row, indent=1, default=str))
"""


def case_dir(base: Path, per_layer: int, seed: int) -> Path:
    return base / f"L{per_layer}_s{seed}"


def run_cases(args, seeds) -> None:
    """Every seed without a row, each in its own process, all at once."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    procs = []
    for s in seeds:
        case = case_dir(Path(args.dir), args.per_layer, s)
        if (case / "row.json").exists():
            continue
        cmd = [sys.executable, "-c", CHILD, args.variant, str(args.aspect), str(s), str(args.per_layer), str(case)]
        procs.append(subprocess.Popen(cmd, env=env))
    for p in procs:
        if p.wait() != 0:
            raise SystemExit(f"a case failed (exit {p.returncode}): see {args.dir}")


def lab_rows(variant: str, aspect: float) -> list[dict]:
    """The lab series' stored rows of ``variant`` at nominal a (40 d)."""
    rows = json.loads(LAB.read_text())["rows"]
    return [r for r in rows if r["variant"] == variant and r["a_nominal"] == aspect]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="contact")
    ap.add_argument("--aspect", type=float, default=1.0)
    ap.add_argument("--per-layer", type=int, default=80)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--dir", default="runs/size_effect", help="the cases' folder (never committed)")
    ap.add_argument("--collect-only", action="store_true", help="no run: store the rows found under --dir")
    _evidence.add_out_argument(ap)
    args = ap.parse_args(argv)
    meta = _evidence.start(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    t0 = time.time()
    if not args.collect_only:
        run_cases(args, seeds)
    from sph_service.study.lab_series import aggregate, slim

    wide = []
    for s in seeds:
        path = case_dir(Path(args.dir), args.per_layer, s) / "row.json"
        if path.exists():
            row = json.loads(path.read_text())
            wide.append(slim({**row, "seed": s, "load_average": row.get("load_average_end")}))
    sizes = {}
    for size, rows in (("40", lab_rows(args.variant, args.aspect)), (str(args.per_layer), wide)):
        # the lab series' own statistics, scalings and target checks (sph_service.study.lab_series)
        sizes[size] = {"rows": rows, "aggregate": aggregate(rows)[args.variant][0] if rows else None}
    result = {
        "what": f"size effect: the lab series' {args.variant} a = {args.aspect:g} column at L_i = {args.per_layer} d "
                "beside its 40 d rows (docs/collapse/lab_series.json)",
        "variant": args.variant, "a_nominal": args.aspect, "sizes": sizes, "wall_s_this_run": time.time() - t0,
    }  # fmt: skip
    _evidence.finish(result, meta, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
