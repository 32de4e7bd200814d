"""From a validated :class:`~sph_service.scene.Scene` to a ready :class:`Simulation`.

The builder resolves the effects into a :class:`StepperSpec` (what gets compiled),
derives the numeric parameters (``params``: the loop's own, then each named effect's
``configure``), and lays out grains and boundaries; the Simulation allocates only the
fields that the named effects declare. All three read the effects registry
(sph_service/engine/effects/), as does :func:`describe_pipeline`.
"""

from __future__ import annotations

import numpy as np

from ..engine import stepper as st
from ..engine.continuity import DENSITY_MODES
from ..engine.effects import EFFECTS, PARAM_SLOTS, spec_flags
from ..engine.kernels import DERIVATIVES, KERNELS, SUPPORT
from ..engine.simulation import Meta, Simulation
from ..scene.loading import SceneError
from .geometry import build_layout


def estimate_particles(scene) -> int:
    """Grain count of a scene without building it (for the particle cap)."""
    g = scene.geometry
    if scene.dimension == 1:
        return g.layers if g.kind == "column" else g.per_layer
    if scene.dimension == 2:
        return g.layers * g.per_layer
    return g.layers * g.per_layer * g.per_layer


def spec_for(scene) -> st.StepperSpec:
    """The compiled structure: each registered effect's switch (effects/registry.py)."""
    return st.StepperSpec(
        dim=scene.dimension,
        kernel=KERNELS[scene.kernel.kind],
        derivative=DERIVATIVES[scene.kernel.derivative],
        reorder_interval=scene.integrator.reorder_interval,
        density=DENSITY_MODES[scene.integrator.density],
        wall_sites=bool(scene.mirror_walls is not None and scene.mirror_walls.wall_sites),
        **spec_flags(scene.pipeline),
    )


def _setter(params):
    """put(NAME, value): params[P_NAME ...] = value (a vector fills its slots)."""

    def put(name, value):
        k = PARAM_SLOTS[name]
        value = np.atleast_1d(np.asarray(value, dtype=np.float64))
        params[k : k + value.size] = value

    return put


def build_simulation(scene) -> Simulation:
    """Build the engine for ``scene``. Raises SceneError for scenes that cannot run."""
    n_est = estimate_particles(scene)
    if n_est > scene.limits.max_particles:
        raise SceneError(
            f"geometry: {n_est} grains exceed limits.max_particles = {scene.limits.max_particles}"
        )
    try:
        lay = build_layout(scene)
    except ValueError as exc:
        raise SceneError(str(exc)) from None
    dim = scene.dimension
    mat = scene.material
    spacing = scene.geometry.spacing * mat.grain_diameter  # particle spacing [m]
    kind = KERNELS[scene.kernel.kind]
    h = scene.kernel.smoothing_scale * spacing
    support = SUPPORT[kind] * h
    if scene.kernel.kind == "composite":
        mass = mat.density * h**dim  # single-particle density condition (2): m W(0) = rho0
    else:
        mass = mat.density * lay.cell_volume  # continuum kernels: rho0 x volume per grain
    spec = spec_for(scene)

    # the loop's own parameters, then each named effect's (its configure)
    params = np.zeros(st.N_PARAMS)
    params[st.P_H] = h
    params[st.P_SUPPORT] = support
    params[st.P_MASS] = mass
    params[st.P_RHO0] = mat.density
    params[st.P_C] = mat.sound_speed
    params[st.P_GAMMA] = mat.gamma
    params[st.P_CU] = scene.integrator.courant
    params[st.P_D] = spacing
    params[st.P_RHO_MAX] = scene.limits.density_bound * mat.density
    params[st.P_GATE_INDEX] = -1
    params[st.P_GATE_T0] = 1e300
    params[st.P_RELAX_UNTIL] = -1.0
    params[st.P_EPS] = 0.01

    walls = []
    names = []
    for name, axis, pos in lay.walls if spec.walls else []:
        walls.append([axis, pos, 0.0, -1e300, 1.0])
        names.append(name)
    gate_index = -1
    if spec.gate:
        gate_index = names.index("gate")
        walls[gate_index][st.W_YLOW] = 0.0
    ctx = {"spec": spec, "spacing": spacing, "gate_index": gate_index}
    put = _setter(params)
    for name in scene.pipeline:
        EFFECTS[name].configure(scene, put, ctx)
    gravity = params[st.P_G0 : st.P_G0 + dim].copy()

    steps_needed = scene.end_time / (scene.integrator.courant * spacing / mat.sound_speed)
    if steps_needed > scene.limits.max_steps:
        raise SceneError(
            f"end_time: needs about {steps_needed:.3g} steps, beyond limits.max_steps = {scene.limits.max_steps}"
        )
    meta = Meta(
        name=scene.name, dim=dim, grain_diameter=spacing, gravity=gravity, wall_names=tuple(names),
        gate_index=gate_index, pipeline=scene.pipeline, column_width=lay.column_width,
        column_height=lay.column_height, grid_top=lay.grid_top,
    )  # fmt: skip
    dtype = np.float32 if scene.integrator.precision == "float32" else np.float64
    bottom = lay.bottom if lay.bottom is not None else np.zeros((0, dim))
    b_origin = lay.bottom_origin if lay.bottom_origin is not None else np.zeros(max(dim - 1, 0))
    b_count = lay.bottom_count if lay.bottom_count is not None else np.ones(max(dim - 1, 0), dtype=np.int64)
    return Simulation(
        spec, params, meta, lay.x, lay.v, np.array(walls, dtype=np.float64).reshape(-1, st.N_WALL_COLS),
        bottom, b_origin, b_count, lay.domain_lo, lay.domain_hi, dtype,
    )  # fmt: skip


def describe_pipeline(scene) -> str:
    """One line per stage of the resolved pipeline, with its parameters."""
    spec = spec_for(scene)
    m = scene.material
    lines = [
        f"scene {scene.name}: {scene.dimension}D, {estimate_particles(scene)} grains, d = {m.grain_diameter} m",
        f"  neighbours   cell list, support H = {SUPPORT[spec.kernel] * scene.kernel.smoothing_scale:g} h, "
        f"kernel {scene.kernel.kind} (k = {scene.kernel.smoothing_scale:g}, derivative: {scene.kernel.derivative})",
    ]
    ctx = {"spec": spec}
    for name in scene.pipeline:
        e = EFFECTS[name]
        lines.append(f"  {e.extra.get('label', name):<12} {e.describe(scene, ctx)}")
    lines.append(f"  integrator   kick-drift-kick, C_u = {scene.integrator.courant}, {scene.integrator.precision}")
    return "\n".join(lines)

