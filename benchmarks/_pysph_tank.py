"""PySPH side of benchmarks/vs_pysph.py: run by the PySPH environment's Python.

    python _pysph_tank.py JSON_PARAMETERS   ->  prints one JSON line

A 2D hydrostatic tank with PySPH's standard weakly compressible scheme (WCSPHScheme:
continuity density, Tait EOS, Monaghan artificial viscosity alpha, XSPH, PEC
integrator, one force evaluation per step), the 2D Wendland C2 kernel
(``WendlandQuintic`` in PySPH's naming) with h = hdx dx, fluid on a square lattice of
spacing dx, walls of three layers of dynamic-boundary solid particles, fixed time step.
This file imports nothing from sph_service: it runs in its own environment.
"""

import json
import sys
import tempfile
import time

import numpy as np
import pysph
from pysph.base.kernels import WendlandQuintic
from pysph.base.utils import get_particle_array_wcsph
from pysph.sph.scheme import WCSPHScheme
from pysph.solver.application import Application

P = json.loads(sys.argv[1])


class Tank(Application):
    def initialize(self):
        self.step_times = []

    def create_particles(self):
        dx, nx, ny, layers = P["dx"], P["nx"], P["ny"], 3
        rho0 = P["rho0"]
        xs = (np.arange(nx) + 0.5) * dx
        ys = (np.arange(ny) + 0.5) * dx
        x, y = (a.ravel() for a in np.meshgrid(xs, ys))
        width = nx * dx
        bx = np.arange(-layers, nx + layers) + 0.5
        by = np.arange(-layers, ny + 10) + 0.5
        X, Y = (a.ravel() * dx for a in np.meshgrid(bx, by))
        wall = (X < 0) | (X > width) | (Y < 0)
        h = P["hdx"] * dx
        m = rho0 * dx * dx
        # hydrostatic initial density is not imposed: both codes start at rho0 and settle
        fluid = get_particle_array_wcsph(name="fluid", x=x, y=y, m=m, h=h, rho=rho0)
        solid = get_particle_array_wcsph(name="solid", x=X[wall], y=Y[wall], m=m, h=h, rho=rho0)
        self.scheme.setup_properties([fluid, solid])
        return [fluid, solid]

    def create_scheme(self):
        return WCSPHScheme(
            ["fluid"], ["solid"], dim=2, rho0=P["rho0"], c0=P["c0"], h0=P["hdx"] * P["dx"], hdx=P["hdx"],
            gamma=P["gamma"], gy=-P["g"], alpha=P["alpha"], beta=0.0,
        )

    def configure_scheme(self):
        self.scheme.configure_solver(kernel=WendlandQuintic(dim=2), dt=P["dt"], tf=P["tf"], pfreq=10**9)

    def post_step(self, solver):
        self.step_times.append(time.perf_counter())


def main():
    out = tempfile.mkdtemp(prefix="pysph_tank_")
    app = Tank(fname="tank", output_dir=out)
    argv = ["--disable-output", "-q", "-d", out]
    if P.get("openmp"):
        argv.append("--openmp")
    app.run(argv)
    t = np.array(app.step_times)
    skip = min(20, len(t) // 4)  # the first steps: memory, caches
    steps = len(t) - 1 - skip
    wall = t[-1] - t[skip]
    fluid = app.particles[0]
    n_f, n_s = fluid.get_number_of_particles(), app.particles[1].get_number_of_particles()
    y, p = np.asarray(fluid.y), np.asarray(fluid.p)
    print(json.dumps({
        "code": "pysph", "n_fluid": int(n_f), "n_solid": int(n_s), "steps_timed": int(steps), "wall_s": float(wall),
        "particle_steps_per_s": n_f * steps / wall, "all_particle_steps_per_s": (n_f + n_s) * steps / wall,
        "y": y.tolist(), "p": p.tolist(), "steps_total": len(t), "pysph_version": pysph.__version__,
    }))


if __name__ == "__main__":
    main()
