"""How often a grain sees two mirror ghosts of the same wall within the support H
(issue 12, docs/contact.md sec. 15): its own ghost and another grain's, or two other
grains' ghosts. Before the contact table keyed a ghost by (wall, grain), such a grain
gave both contacts one spring slot (key -1 - w). Prints one JSON object.

    python benchmarks/ghost_pairs.py [--cases lab2d,3d] [--out FILE]

Cases: ``lab2d``, the lab contact scene of
sph_service.contact.lab_scenes.scene_toml("contact", 1, 1, 10) (a = 1, 10 grains a
layer, 120 grains) from the start through the gate's opening (0.4 s) to its end
(gate + 6 tau); ``3d``, configs/collapse_3d_contact (36 spheres, 0.4 s). After every
step: for each grain, the ghosts (boundary entries other than the bottom row) with
0 < |x_i - x_ghost| < H, grouped by wall. Reported: the steps in which some grain had
two ghosts of one wall within H, the grains that ever did, (apart) how often a grain
had another grain's ghost within H at all, and the closest any grain came to another
grain's ghost, in units of H. No timing is reported.
"""

from __future__ import annotations

import argparse
import sys
import tomllib

import _evidence  # noqa: F401  (thread settings before numba)
import numpy as np


def lab_sim():
    from sph_service.assembly import build_simulation
    from sph_service.contact.lab_scenes import scene_toml
    from sph_service.scene import load_scene

    _name, text, _num = scene_toml("contact", 1, 1, 10)
    scene = load_scene(tomllib.loads(text))
    return build_simulation(scene), float(scene.end_time)


def shipped_sim(name):
    from sph_service.assembly import build_simulation
    from sph_service.scene import load_scene

    scene = load_scene(name)
    return build_simulation(scene), float(scene.end_time)


def ghost_census(sim):
    """(grains with two ghosts of one wall within H, grains with another grain's
    ghost within H, the smallest distance [m] from a grain to another grain's ghost)
    at the current state: two sets of grain ids and a float (inf: none)."""
    from sph_service.engine import stepper as st
    from sph_service.engine.effects.mirror_walls import BOTTOM

    n_b = int(sim.status[3])
    H = float(sim.params[st.P_SUPPORT])
    ghost = np.nonzero(sim.bsrc[:n_b] != BOTTOM)[0]
    if ghost.size == 0:
        return set(), set(), np.inf
    d = np.linalg.norm(sim.x[:, None, :] - sim.bx[ghost][None, :, :], axis=-1)  # (n, ghosts)
    near = (d < H) & (d > 0.0)
    twice, other = set(), set()
    src, wall = sim.bsrc[ghost], sim.bwall[ghost]
    others = src[None, :] != np.arange(sim.n)[:, None]
    closest = float(d[others].min()) if others.any() else np.inf
    for i in np.nonzero(near.any(1))[0]:
        ks = np.nonzero(near[i])[0]
        walls, counts = np.unique(wall[ks], return_counts=True)
        if (counts > 1).any():
            twice.add(int(sim.ids[i]))
        if (src[ks] != i).any():
            other.add(int(sim.ids[i]))
    return twice, other, closest


def census(sim, t_end):
    """Step by step to t_end: the counts of :func:`ghost_census`."""
    steps = steps_twice = steps_other = 0
    grains_twice, grains_other = set(), set()
    first = None
    closest = np.inf
    sim.initialise()
    while sim.time < t_end - 1e-12:
        sim.advance_to(t_end, max_steps=1)
        steps += 1
        twice, other, near = ghost_census(sim)
        closest = min(closest, near)
        if twice:
            steps_twice += 1
            first = sim.time if first is None else first
        steps_other += bool(other)
        grains_twice |= twice
        grains_other |= other
    from sph_service.engine import stepper as st

    return {"grains": sim.n, "steps": steps, "support_H": float(sim.params[st.P_SUPPORT]),
            "steps_with_two_ghosts_of_one_wall": steps_twice, "grains_with_two_ghosts_of_one_wall": len(grains_twice),
            "first_time_two_ghosts_s": first, "steps_with_another_grains_ghost": steps_other,
            "grains_with_another_grains_ghost": len(grains_other),
            "closest_other_grains_ghost_over_H": closest / float(sim.params[st.P_SUPPORT])}  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="lab2d,3d")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    meta = _evidence.start(argv)
    out = {}
    for case in args.cases.split(","):
        if case == "lab2d":
            sim, t_end = lab_sim()
        elif case == "3d":
            sim, t_end = shipped_sim("collapse_3d_contact")
        else:
            raise SystemExit(f"--cases: unknown case {case!r} (lab2d, 3d)")
        out[case] = census(sim, t_end)
        print(case, out[case], file=sys.stderr, flush=True)
    _evidence.finish({"cases": out}, meta, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
