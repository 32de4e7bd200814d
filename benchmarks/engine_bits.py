"""Bit-for-bit A/B of the engine against another checkout: run eight small scenes (2D
summation and continuity, friction with a wide kernel, a wide kernel, 3D, 1D, and the
four contact effects of issue 12 in 2D and 3D) for 300 steps and store x, u, rho, P,
ids, walls and the energy budget; the contact cases also omega and the contact table
(keys, count, springs, rolling torques), so that a change of the contact pass shows.

    python benchmarks/engine_bits.py /tmp/sph_ref_xxx /tmp/ref.npz    # the other checkout
    python benchmarks/engine_bits.py . /tmp/new.npz                    # this one
    python benchmarks/engine_bits.py --compare /tmp/ref.npz /tmp/new.npz

(issue 14: the effects restructuring is bit-identical to 3ce8d8c on all six. The two
contact cases were added after 40e326b: against an older checkout they read DIFFERS
because they are missing there -- contact_3d's scene, configs/collapse_3d_contact, is new.)
"""
import sys

import numpy as np

if sys.argv[1] == "--compare":
    a, b = np.load(sys.argv[2]), np.load(sys.argv[3])
    bad = 0
    for k in sorted(set(a.files) | set(b.files)):
        same = k in a.files and k in b.files and a[k].shape == b[k].shape and np.array_equal(a[k], b[k])
        bad += not same
        print(k, "identical" if same else "DIFFERS")
    raise SystemExit(1 if bad else 0)

sys.path.insert(0, sys.argv[1])
from sph_service.threads import configure_threads  # noqa: E402  (before numba starts threads)

configure_threads()
from tests._scenes import sim_of  # noqa: E402
out = {}
#: the contact cases: the four contact effects (issue 12), friction high enough that
#: contacts stick, rolling resistance and a dashpot (test_contact_engine.full_sim's set)
CONTACT_EFFECTS = ["gravity", "pressure", "dissipation", "rotation", "tangential_spring", "rolling_resistance",
                   "restitution", "mirror_walls", "bottom_particles", "gate", "relaxation"]
CONTACT = {"friction_coefficient": 0.5, "wall_friction_coefficient": 0.4, "rolling_coefficient": 0.1,
           "restitution": 0.7, "tangential_damping": 0.3}
cases = {
 "collapse": ("paper_collapse", dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2, gate__open_time=0.01)),
 "collapse_cont": ("paper_collapse", dict(geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2, gate__open_time=0.01, integrator__density="continuity")),
 "friction_wide": ("paper_collapse", dict(effects=["gravity", "pressure", "dissipation", "friction", "mirror_walls", "bottom_particles", "gate", "relaxation"], geometry__layers=5, geometry__per_layer=6, geometry__jitter=0.15, geometry__channel_length=0.2, gate__open_time=0.01, friction__coefficient=0.5, kernel__kind="wendland_c2", kernel__smoothing_scale=1.3)),
 "wide": ("paper_collapse", dict(geometry__layers=5, geometry__per_layer=6, geometry__jitter=0.15, geometry__channel_length=0.2, gate__open_time=0.01, kernel__kind="wendland_c2", kernel__smoothing_scale=1.3)),
 "3d": ("collapse_3d", dict(geometry__layers=3, geometry__per_layer=3, geometry__jitter=0.15)),
 "1d": ("column_1d", dict(geometry__layers=8, geometry__jitter=0.2)),
 "contact_2d": ("paper_collapse", dict(effects=CONTACT_EFFECTS, contact=CONTACT, kernel__derivative="analytic", geometry__layers=6, geometry__per_layer=7, geometry__jitter=0.15, geometry__channel_length=0.2, gate__open_time=0.01)),
 "contact_3d": ("collapse_3d_contact", dict(contact=CONTACT, geometry__layers=3, geometry__per_layer=3, geometry__jitter=0.15, gate__open_time=0.01)),
}
#: fields of the contact effects stored for the contact cases
CONTACT_FIELDS = ("omega", "alpha", "c_keys", "c_count", "c_spring", "c_roll")
only = sys.argv[3:] or list(cases)
for k in only:
    name, kw = cases[k]
    try:
        sim = sim_of(name, **kw)
    except Exception as exc:
        print(k, "build failed", exc); continue
    sim.advance_to(0.03, max_steps=300)
    e = sim.energy()
    for f in ("x", "v", "rho", "p", "ids", "walls") + (CONTACT_FIELDS if k.startswith("contact_") else ()):
        out[f"{k}.{f}"] = getattr(sim, f)
    out[f"{k}.energy"] = np.array([e[q] for q in sorted(e)])
    out[f"{k}.step"] = np.array(sim.step)
    print(k, sim.step, sorted(e))
np.savez(sys.argv[2], **out)
