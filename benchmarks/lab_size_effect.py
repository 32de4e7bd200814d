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
The stored JSON holds the wide column's rows and the 40 d rows of the same variant and a,
each with its code version; docs/contact.md quotes it (python -m sph_service.docs).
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

#: the row's fields the stored result keeps (sph_service.study.collapse.lab_row, final_motion)
KEEP = ("variant", "a_nominal", "seed", "aspect_ratio", "status", "n_particles", "came_to_rest",
        "time_to_rest_after_gate_tau", "tau_s", "normalised_runout_front", "normalised_runout_farthest",
        "final_height_over_H_i", "repose_deg", "final_kinetic_over_threshold", "kinetic_outside_fraction",
        "outside_grains", "case_wall_s", "case_cpu_s", "code_version")  # fmt: skip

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
    return [{k: r.get(k) for k in KEEP} for r in rows if r["variant"] == variant and r["a_nominal"] == aspect]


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
    wide = []
    for s in seeds:
        path = case_dir(Path(args.dir), args.per_layer, s) / "row.json"
        if path.exists():
            row = json.loads(path.read_text())
            wide.append({**{k: row.get(k) for k in KEEP}, "seed": s})
    from sph_service.contact.lab_scalings import runout_2d_rods

    sizes = {"40": lab_rows(args.variant, args.aspect), str(args.per_layer): wide}
    for rows in sizes.values():
        for r in rows:  # the true-2D family's runout at the column's built a (docs/collapse.md)
            r["rods"] = float(runout_2d_rods(r["aspect_ratio"])) if r.get("aspect_ratio") else None
    result = {
        "what": f"size effect: the lab series' {args.variant} a = {args.aspect:g} column at L_i = {args.per_layer} d "
                "beside its 40 d rows (docs/collapse/lab_series.json)",
        "variant": args.variant, "a_nominal": args.aspect,
        "rods": "true 2D rods: 3.25 a^0.96 (0.65 < a < 1.5), 3.80 a^0.73 above (arXiv:1512.05180)",
        "sizes": sizes,
        "wall_s_this_run": time.time() - t0,
    }  # fmt: skip
    _evidence.finish(result, meta, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
