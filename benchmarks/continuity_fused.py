"""Density by continuity: the stepper's sums inside its pair loops against the passes
they replaced, in one process, on benchmarks/vs_pysph.py's tank (issue 15).

    python benchmarks/continuity_fused.py [--reps 100] [--rounds 10] [--out FILE]

The stepper sums S^new in its density pass (pairs.pair_sums with ``advance``, after
continuity.continuity_start) and the next step's old sum T in its force pass
(forces.grain_forces), pair after pair (engine/continuity.py). Here both are timed
against what they replaced, on the same arrays of the tank (5,022 grains, Wendland C2,
h = 1.3 dx, mirror walls and floor, 20 steps from rest): ``density``: continuity_start
+ the density pass with ``advance`` against the density pass without it +
continuity.continuity_density; ``forces``: the force pass of the continuity tank against
the same force pass compiled for summation (no T) + continuity.continuity_memory. The
pass drivers are benchmarks/_pass_drivers.py's serial ones (1 thread: the serial twin's
code). Each figure: the best of ``rounds`` rounds of ``reps`` calls, the variants
interleaved (order reversed every other round), CPU ns per grain (``time.process_time``:
the time the process waited for a core on a shared machine is left out, not the caches
the other processes share). The state is restored after each round. Also reported: the
largest relative difference of rho, P, T and a between the two ways (round-off: the
passes add four partial sums).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import _evidence  # noqa: F401  (first: the OpenMP wait policy before numba loads)


def measure(reps: int, rounds: int) -> dict:
    import numba
    import numpy as np

    import vs_pysph
    from _pass_drivers import make_drivers
    from _passes import PassStep
    from sph_service.engine import stepper as st
    from sph_service.engine.continuity import SUMMATION, continuity_density_serial, continuity_memory_serial

    numba.set_num_threads(1)
    sim = vs_pysph.engine_simulation(vs_pysph.problem(), "continuity")
    sim.initialise()
    sim.advance_to(1e3, max_steps=20)
    pc = PassStep(sim, False)
    Dc, Ds = pc.D, make_drivers(dataclasses.replace(sim.spec, density=SUMMATION), False)
    n, p, n_b = sim.n, sim.params, int(sim.status[3])
    fa = (n, sim.x, sim.v, sim.rho, sim.p, sim.ids, sim.x, sim.v, sim.rho, sim._irs, sim.p, sim.bx, sim.bv, sim.brho,
          sim.bp, sim.bsrc, sim.bwall, sim.walls, sim.order, sim.dom_lo, sim.dom_hi, sim._near, sim._near_n,
          sim._nbr_f, sim._nbr_w, sim.cont_t, pc.cscale, pc.consts, sim.a, sim.a_fric, sim.a_diss, sim.a_bnd,
          sim._booked(), p, sim.n_fixed, pc.H, sim._flag, p[st.P_RHO_MAX], pc.pair_c)  # fmt: skip

    def density(advance):
        Dc["density"](n, sim.order, sim.x, sim.bx, sim._nbr, sim._nbr_n, sim._near, sim._near_n, sim._nbr_f,
                      sim._nbr_w, False, pc.pconsts, pc.m, pc.inv_hd, pc.rho0, pc.c2, pc.gamma, advance, pc.cscale,
                      sim.cont_t, sim.tmp_sca, sim.brho, sim.rho, sim.p, sim.rho, sim._irs, sim.p)  # fmt: skip

    def density_passes():
        density(False)
        continuity_density_serial(n, pc.m, sim.dim, pc.rho0, pc.c2, pc.gamma, pc.h, sim.rho, sim.p, sim.cont_t,
                                  sim.rho, sim._irs, sim.p, sim.tmp_sca, sim.order, sim._near, sim._near_n,
                                  sim._nbr_w, sim.brho, sim.bsrc, sim.n_fixed, n_b)  # fmt: skip

    def density_fused():
        Dc["cont_start"](n, sim.rho, sim.tmp_sca, sim.order, sim.brho, sim.bsrc, sim.n_fixed, n_b)
        density(True)

    def forces_passes():
        Ds["forces"](*fa)
        continuity_memory_serial(n, pc.m, sim.dim, pc.h, sim.cont_t, sim._irs, sim.order, sim._near, sim._near_n,
                                 sim._nbr_w, sim.brho)  # fmt: skip

    def forces_fused():
        Dc["forces"](*fa)

    kept = [a.copy() for a in (sim.rho, sim.p, sim.cont_t, sim.brho, sim.a)]

    def restore():
        for a, b in zip((sim.rho, sim.p, sim.cont_t, sim.brho, sim.a), kept):
            a[:] = b

    variants = {"density_passes": density_passes, "density_fused": density_fused,
                "forces_passes": forces_passes, "forces_fused": forces_fused}  # fmt: skip
    diff = {}
    for what in ("density", "forces"):
        outs = []
        for k in (f"{what}_passes", f"{what}_fused"):
            restore()
            variants[k]()
            outs.append([a.copy() for a in (sim.rho, sim.p, sim.cont_t, sim.a)])
        diff[what] = max(float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300))) for a, b in zip(*outs))
    restore()
    best = {k: math.inf for k in variants}
    for r in range(rounds):
        for k in list(variants) if r % 2 == 0 else list(variants)[::-1]:
            c0 = time.process_time()
            for _ in range(reps):
                variants[k]()
            best[k] = min(best[k], (time.process_time() - c0) * 1e9 / (reps * n))
            restore()
    return {"n": n, "reps": reps, "rounds": rounds, "cpu_ns_per_grain": best,
            "fused_over_passes": {w: best[f"{w}_fused"] / best[f"{w}_passes"] for w in ("density", "forces")},
            "max_relative_difference": diff}  # fmt: skip


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=100, help="calls per timed round (default 100)")
    ap.add_argument("--rounds", type=int, default=10, help="interleaved rounds; the best is kept (default 10)")
    _evidence.add_out_argument(ap)
    args = ap.parse_args(argv)
    meta = _evidence.start(argv)
    return _evidence.finish(measure(args.reps, args.rounds), meta, args.out, indent=1)


if __name__ == "__main__":
    main()
