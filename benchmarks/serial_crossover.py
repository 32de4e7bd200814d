"""Where the parallel time loop starts to pay (simulation.SERIAL_BELOW, issue 15).

    python benchmarks/serial_crossover.py                              # N = 500 .. 16000, 2 threads
    python benchmarks/serial_crossover.py --sizes 1000,4000 --threads 2 --rounds 5 --out FILE
    python benchmarks/serial_crossover.py --scene configs/sweeps/lab_series/lab_contact_a2.toml --sizes 800,1600,3720

Per N: benchmarks/engine.py's 2D tank widened to about N grains (tank_scene: per_layer x
layers, jittered by 10 % of d, 20 steps before timing), built twice: one run by the
stepper's serial twin, one by its parallel compilation (stepper.make_stepper), on
``--threads`` numba threads. Per round each runs ``steps`` steps (3e6 / N, 20 to 2000),
the serial one first in even rounds and second in odd ones, so that a change of load
hits both; a figure is the best round, in ns per particle-step. ``parallel_over_serial``
below 1: the parallel loops are faster at that N, where SERIAL_BELOW should lie below.

``--scene S`` (a shipped scene's name or a TOML path, a column: ``geometry.layers`` x
``geometry.per_layer``): that scene instead of the tank, cut to about N grains by its
number of layers (its grains per layer kept; N beyond the scene's own: more layers),
timed from its start (its columns settle under gravity, gate closed), 20 steps first:
e.g. the contact-physics issue's a = 2 lab column (rotation, tangential springs,
rolling resistance, restitution: each grain's step several times a resting tank's,
benchmarks/results/contact_cost.json), where the parallel loops may pay below SERIAL_BELOW.

Both compilations make the same steps: the per-grain sums are the same loops in the
same order, only the reductions of the bookings (acc[]) are summed in another order,
so the positions and velocities after the timed steps are compared bit for bit
(``same_state``). Quote it from an idle machine only: on a loaded one every fork/join
of the parallel loops waits for a core. The load average is recorded (metadata).
"""

from __future__ import annotations

import argparse
import math
import time

import _evidence  # noqa: F401  (first: the OpenMP wait policy before numba loads)

#: the default grain counts
SIZES = (500, 1000, 2000, 4000, 8000, 16000)


def tank_shape(n: int) -> tuple[int, int]:
    """(grains per layer, layers) of a tank of about n grains, as wide as engine.SIZES'
    (40 x 25 for 10^3: per_layer^2 = 1.6 n)."""
    per_layer = max(4, int(round(math.sqrt(1.6 * n))))
    return per_layer, max(2, int(round(n / per_layer)))


def scene_cut(source: str, n: int):
    """The column scene ``source`` with about n grains: its grains per layer, n / that layers."""
    from sph_service.scene import load_scene

    scene = load_scene(source)
    per_layer = scene.geometry.per_layer
    return load_scene(source, {"geometry.layers": max(2, int(round(n / per_layer)))})


def crossover(n_target: int, threads: int, rounds: int, steps: int | None = None,
              scene_source: str | None = None) -> dict:
    import numba
    import numpy as np

    import engine
    from sph_service.assembly import build_simulation

    scene = scene_cut(scene_source, n_target) if scene_source else engine.tank_scene(*tank_shape(n_target))
    sims = {}
    for label, parallel in (("serial", False), ("parallel", True)):
        sim = build_simulation(scene)
        sim.parallel = parallel  # (stepper.make_stepper's choice, read at every call)
        if scene_source:
            sim.initialise()
            sim.advance_to(1e3, max_steps=20)
        else:
            engine.start(sim, False)
        sims[label] = sim
    numba.set_num_threads(threads)
    n = sims["serial"].n
    steps = steps or int(max(20, min(2000, 3e6 // n)))
    for sim in sims.values():
        sim.advance_to(1e3, max_steps=2)  # compile or load; the thread pool at this count
    best = {label: math.inf for label in sims}
    for r in range(rounds):
        for label in ("serial", "parallel") if r % 2 == 0 else ("parallel", "serial"):
            t0 = time.perf_counter()
            sims[label].advance_to(1e3, max_steps=steps)
            best[label] = min(best[label], time.perf_counter() - t0)
    a, b = sims["serial"], sims["parallel"]
    same = a.step == b.step and np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    ns = {label: best[label] * 1e9 / (n * steps) for label in best}
    return {"n": n, "threads": threads, "steps_per_round": steps, "ns_per_particle_step_serial": ns["serial"],
            "ns_per_particle_step_parallel": ns["parallel"], "parallel_over_serial": ns["parallel"] / ns["serial"],
            "same_state": bool(same)}  # fmt: skip


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="comma-separated grain counts")
    ap.add_argument("--threads", type=int, default=2, help="numba threads of both runs (default 2)")
    ap.add_argument("--rounds", type=int, default=5, help="timed calls per compilation; the best is kept")
    ap.add_argument("--steps", type=int, default=None, help="steps per timed call (default 3e6 / N, 20 to 2000)")
    ap.add_argument("--scene", default=None, help="a column scene (shipped name or TOML path) cut to each N by its "
                    "layers, instead of the tank (module docstring)")
    _evidence.add_out_argument(ap)
    args = ap.parse_args(argv)
    import numba

    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        ap.error(f"--threads: {args.threads} is not between 1 and {numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    if any(s < 8 for s in sizes):
        ap.error(f"--sizes: {sizes} holds a count under 8 grains")
    meta = _evidence.start(argv)
    from sph_service.engine.simulation import SERIAL_BELOW

    rows = [crossover(s, args.threads, args.rounds, args.steps, args.scene) for s in sizes]
    faster = [r["n"] for r in rows if r["parallel_over_serial"] < 1.0]
    what = f"{args.scene}, cut by its layers" if args.scene else "tank_scene (benchmarks/engine.py), widened"
    result = {"scene": what, "serial_below": SERIAL_BELOW, "sizes": rows,
              "smallest_n_parallel_faster": min(faster) if faster else None}  # fmt: skip
    return _evidence.finish(result, meta, args.out, indent=1)


if __name__ == "__main__":
    main()
