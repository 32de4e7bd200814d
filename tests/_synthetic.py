"""Deterministic synthetic runs for the recorder tests (also imported by the crash child)."""

from __future__ import annotations

import numpy as np

from sph_service.engine.observer import Frame, RunInfo, Wall

SCENE_TOML = 'name = "dam_break"\n[grains]\ndiameter = 0.002\n[effects]\nlist = ["gravity", "pressure"]\n'


def make_info(dim: int = 2, n: int = 64, seed: int = 0) -> RunInfo:
    rng = np.random.default_rng(seed)
    walls = (
        Wall(axis=0, position=0.0, side=1, y_min=0.0, y_max=0.3, name="left"),
        Wall(axis=0, position=0.2, side=-1, y_min=0.0, y_max=0.3, name="gate"),
    )
    return RunInfo(
        run_id=f"run-{dim}d-{seed}",
        scene_name="dam_break",
        dim=dim,
        n_particles=n,
        grain_diameter=0.002,
        bottom_positions=rng.random((16, dim)).astype(np.float32),
        walls=walls,
        domain_min=np.zeros(dim, np.float32),
        domain_max=np.full(dim, 0.5, np.float32),
        scene_toml=SCENE_TOML,
        pipeline=("gravity", "pressure", "integrate"),
        end_time=1.0,
    )


def make_frame(info: RunInfo, i: int, seed: int = 0) -> Frame:
    rng = np.random.default_rng([seed, i])
    n, d = info.n_particles, info.dim
    walls = info.walls if i < 10 else info.walls[:1]  # the gate is lifted at frame 10
    return Frame(
        time=0.01 * i,
        step=25 * i,
        positions=rng.random((n, d)).astype(np.float32),
        velocities=rng.normal(size=(n, d)).astype(np.float32),
        density=(1500 + rng.random(n)).astype(np.float32),
        pressure=(1e4 * rng.random(n)).astype(np.float32),
        ids=rng.permutation(n).astype(np.int32),
        scalars={"kinetic_energy": float(rng.random()), "max_pressure": float(1e4 * rng.random())},
        walls=walls,
    )
