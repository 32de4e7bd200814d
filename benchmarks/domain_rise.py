"""How high grains rise in a lab collapse: evidence for the domain rule (issue 12,
sph_service/contact/domain_check.py, docs/contact.md sec. 11).

    python benchmarks/domain_rise.py configs/sweeps/lab_series/lab_friction_a2.toml --seeds 1,2 --top 4.6
        [--out benchmarks/results/domain_rise_friction_a2.json]

Runs the scene (its jitter seed and open domain top overridden) from the start to its end
time and samples, every 0.01 s, the highest top edge of any grain; reports it against the
column's top edge, as (peak - column top) / column top in units of H_top, and the run's end
(a grain that leaves the domain stops it with the divergence message).
"""

from __future__ import annotations

import argparse
import time

import _evidence  # first: the OpenMP wait policy before numba loads


def rise(path: str, seed: int, top: float) -> dict:
    from sph_service.assembly import build_simulation
    from sph_service.scene import load_scene

    sc = load_scene(path, {"geometry.seed": seed, "geometry.domain_height": top})
    sim = build_simulation(sc)
    d = sc.material.grain_diameter
    column_top = float(sim.x[:, -1].max()) + 0.5 * d
    sim.initialise()
    peak, t_peak, status, t0 = 0.0, 0.0, "done", time.time()
    while sim.time < sc.end_time - 1e-9:
        try:
            sim.advance_to(min(sim.time + 0.01, sc.end_time))
        except Exception as exc:  # DivergenceError: e.g. a grain left through the top
            status = f"{type(exc).__name__}: {exc}"
            break
        y = float(sim.x[:, -1].max()) + 0.5 * d
        if y > peak:
            peak, t_peak = y, sim.time
    return {"seed": seed, "top": top, "column_top": column_top, "peak_top_edge": peak,
            "rise_over_H": (peak - column_top) / column_top, "t_peak": t_peak, "end": sim.time,
            "status": status, "wall_s": time.time() - t0}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--top", type=float, required=True, help="open domain top [m]")
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    meta = _evidence.start(argv)
    rows = [rise(args.scene, int(s), args.top) for s in args.seeds.split(",")]
    _evidence.finish({"scene": args.scene, "runs": rows}, meta, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
