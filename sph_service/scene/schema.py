"""The scene schema. Every physical field states its units; every field is validated.

pydantic does the validation because its errors carry the field path
(``material.sound_speed``), refuse unknown keys, refuse NaN and infinity, and check
types -- which a hand-written checker would repeat for every field.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..engine.effects import PipelineError, resolve_pipeline
from ..engine.kernels import KERNELS


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=False)


class Material(_Strict):
    grain_diameter: float = Field(gt=0.0, le=10.0, description="nominal grain diameter d [m]")
    density: float = Field(gt=0.0, le=1e5, description="nominal density rho0 [kg/m^3]")
    sound_speed: float = Field(gt=0.0, le=1e5, description="elastic wave speed c_s [m/s]")
    gamma: float = Field(1.0, ge=1.0, le=10.0, description="EOS exponent gamma [-]")


class Kernel(_Strict):
    kind: Literal["composite", "cubic_spline", "wendland_c2", "lucy", "muller"] = Field(
        "composite", description="smoothing kernel"
    )
    derivative: Literal["composite", "analytic"] = Field(
        "composite",
        description="composite kernel only: the paper's composite dW/dr (eq. 15) or the analytic dW/dr of W",
    )
    smoothing_scale: float = Field(1.0, gt=0.0, le=4.0, description="k = h/d [-]")


class Integrator(_Strict):
    courant: float = Field(0.2, gt=0.0, le=1.0, description="Courant number C_u [-]")
    density: Literal["summation", "continuity"] = Field(
        "summation",
        description="density: summation (10), or continuity paired with (11), each pair's increment "
        "integrated exactly over the step (docs/model.md finding 5; summation gives it at step 0)",
    )
    precision: Literal["float64", "float32"] = Field("float64", description="storage precision of grain arrays")
    reorder_interval: int = Field(16, ge=1, le=100000, description="steps between re-sorting grains into cell order")


class Geometry(_Strict):
    kind: Literal["column", "tank", "cluster", "block"] = Field(description="initial arrangement")
    layers: int = Field(ge=1, le=100000, description="number of horizontal layers [-]")
    per_layer: int = Field(ge=1, le=100000, description="grains per layer (per row in 3D) [-]")
    spacing: float = Field(1.0, gt=0.05, le=10.0, description="lattice spacing in units of d [-]")
    channel_length: float | None = Field(None, gt=0.0, description="length of the channel floor [m]")
    gate_position: float | None = Field(None, gt=0.0, description="x of the gate [m] (default: just right of the column)")
    domain_height: float | None = Field(None, gt=0.0, description="top of the domain [m] (default: 3 x column height)")
    packing: Literal["lattice", "deposited"] = Field(
        "lattice",
        description="column and tank, 2D: 'lattice' (the paper's hexagonal lattice) or 'deposited' (a random "
        "packing by sequential deposition, Visscher & Bolsterli 1972, levelled at the lattice's height; "
        "assembly/packing.py)",
    )
    jitter: float = Field(0.0, ge=0.0, le=0.5, description="random displacement, fraction of d [-]")
    compression: float = Field(0.0, ge=0.0, le=0.5, description="initial compression of the lattice [-]")
    seed: int = Field(0, ge=0, description="random seed of the jitter and of the deposited packing")
    velocity: list[float] | None = Field(None, description="initial velocity of every grain [m/s] (block)")
    wall_gap: float | None = Field(None, ge=0.0, description="block: distance from block to the right wall [m]")
    coincident_pairs: int = Field(0, ge=0, description="hard case: grains moved onto a neighbour's position")
    on_wall: int = Field(0, ge=0, description="hard case: grains moved exactly onto the left wall")


class Gravity(_Strict):
    g: list[float] = Field(description="gravitational acceleration vector [m/s^2], one entry per dimension")


class Dissipation(_Strict):
    mu: float = Field(0.01, ge=0.0, le=100.0, description="Monaghan coefficient mu [-]")
    eps: float = Field(0.01, gt=0.0, le=10.0, description="regulariser epsilon [-]")


class Friction(_Strict):
    """Regularised Coulomb friction (docs/friction.md). Give ``coefficient`` or ``angle_deg``."""

    coefficient: float | None = Field(None, ge=0.0, le=10.0, description="grain-grain friction coefficient mu_f [-]")
    angle_deg: float | None = Field(
        None, ge=0.0, lt=90.0, description="grain-grain friction angle [deg] (mu_f = tan of it)"
    )
    wall_coefficient: float | None = Field(
        None, ge=0.0, le=10.0, description="grain-wall and grain-bottom-row coefficient [-] (default: mu_f)"
    )
    slip_speed: float = Field(
        1e-3, gt=0.0, le=10.0, description="regularisation speed u_slip [m/s]: linear drag below it"
    )

    @model_validator(mode="after")
    def _one_of(self):
        if (self.coefficient is None) == (self.angle_deg is None):
            raise ValueError("friction: give exactly one of 'coefficient' and 'angle_deg'")
        return self

    @property
    def mu(self) -> float:
        return self.coefficient if self.coefficient is not None else math.tan(math.radians(self.angle_deg))

    @property
    def mu_wall(self) -> float:
        return self.mu if self.wall_coefficient is None else self.wall_coefficient


class Contact(_Strict):
    """The contact effects' parameters (issue 12, docs/contact.md): rotation,
    tangential_spring, rolling_resistance, restitution. Each effect reads its own."""

    friction_coefficient: float | None = Field(
        None, ge=0.0, le=10.0, description="tangential_spring: grain-grain friction coefficient mu_f [-]")
    wall_friction_coefficient: float | None = Field(
        None, ge=0.0, le=10.0, description="tangential_spring: grain-wall and grain-bottom-row coefficient [-] "
        "(default: mu_f)")
    tangential_stiffness_ratio: float | None = Field(
        None, gt=0.0, le=2.0, description="tangential_spring: k_t / k_eq [-] (default 1/3 discs, 2/7 spheres)")
    tangential_damping: float = Field(
        0.0, ge=0.0, le=1.0, description="tangential_spring: damping ratio zeta_t of the tangential spring [-]")
    rolling_coefficient: float | None = Field(
        None, ge=0.0, le=1.0, description="rolling_resistance: rolling coefficient mu_r [-] (Ai et al. 2011)")
    rolling_damping: float = Field(
        0.3, ge=0.0, le=1.0, description="rolling_resistance: damping ratio eta_r [-] (Ai et al. 2011: 0.3)")
    restitution: float | None = Field(
        None, gt=0.0, le=1.0, description="restitution: normal coefficient of restitution e [-]")

    @property
    def mu_wall(self) -> float:
        return self.friction_coefficient if self.wall_friction_coefficient is None else self.wall_friction_coefficient

    def kappa_t(self, dim: int) -> float:
        if self.tangential_stiffness_ratio is not None:
            return self.tangential_stiffness_ratio
        return 1.0 / 3.0 if dim <= 2 else 2.0 / 7.0


#: which [contact] field each contact effect needs
CONTACT_NEEDS = {"tangential_spring": "friction_coefficient", "rolling_resistance": "rolling_coefficient",
                 "restitution": "restitution", "rotation": None}  # fmt: skip


class MirrorWalls(_Strict):
    right: bool = Field(True, description="a wall at the far end of the channel")
    left: bool = Field(True, description="a wall at x = 0")
    sides: bool = Field(True, description="3D: walls at y = 0 and y = width")
    floor: bool = Field(
        False,
        description="a mirror wall half a layer below the lowest layer (a continuum tank's floor; "
        "use it instead of bottom_particles)",
    )
    wall_sites: bool = Field(
        False,
        description="a boundary particle on the wall line beside each grain one spacing from a side wall, where the "
        "mirror leaves a lattice site empty (docs/hydrostatic.md, wall sites; for a column at rest)",
    )


class BottomParticles(_Strict):
    fit_window: float = Field(2.5, gt=0.5, le=10.0, description="vertical reach of the pressure fit, in d [-]")


class WallCorrection(_Strict):
    """Effect wall_correction (engine/effects/wall_correction.py, docs/hydrostatic.md)."""

    reach: float = Field(1.5, ge=0.0, le=10.0, description="grains within this distance of a wall are corrected, in d [-]")
    bottom: float = Field(
        0.0, ge=0.0, le=100.0, description="grains at most this high above the bottom row are corrected too, in d [-]"
    )
    min_det: float = Field(0.1, gt=0.0, le=1.0, description="smallest |det| of the moment matrix inverted [-]")
    adami_bottom: bool = Field(
        False, description="the bottom row's pressure per pair, P_i + rho_i g.(x_b - x_i) (Adami et al. 2012, eq. 27)"
    )
    adami_walls: bool = Field(
        False, description="the wall ghosts' pressure per pair, P_i + rho_i g.(x_g - x_i), for the corrected grains "
        "(Adami et al. 2012, eq. 27)"
    )


class Gate(_Strict):
    open_time: float = Field(ge=0.0, description="time the gate opens [s]")
    lift_speed: float = Field(0.0, ge=0.0, le=1e3, description="lift speed [m/s]; 0 removes it at once")


class Relaxation(_Strict):
    rate: float = Field(1000.0, gt=0.0, le=1e7, description="relaxation rate 1/tau [1/s]")
    until: float | None = Field(None, ge=0.0, description="end of relaxation [s] (default: when the gate opens)")


class Output(_Strict):
    frame_interval: float = Field(1.0 / 30.0, gt=0.0, description="simulated time between frames [s]")


class Rest(_Strict):
    kinetic_threshold: float = Field(
        1e-4, gt=0.0, description="at rest when KE < this x N m |g| d [-]"
    )
    duration: float = Field(0.1, ge=0.0, description="KE must stay below the threshold this long [s]")
    stop_at_rest: bool = Field(True, description="end the run when the heap is at rest after the gate opened")


class Limits(_Strict):
    """A scene's own caps. A service holds every run to its own limits as well (its
    flags, ``info.limits``): a scene can lower them, never raise them -- the smaller of
    the two applies."""

    max_particles: int = Field(
        2_000_000, ge=1, description="refuse scenes with more particles: grains + bottom particles + ghost slots [-]"
    )
    density_bound: float = Field(3.0, gt=1.0, description="divergence when rho > this x rho0 [-]")
    max_steps: int = Field(
        50_000_000, ge=1, description="refuse runs needing more steps (CFL bound), stop runs that make more [-]"
    )
    max_memory: int | None = Field(None, ge=1, description="refuse runs whose arrays need more memory [bytes]")
    max_run_seconds: float | None = Field(
        None, gt=0.0, description="stop the run (failed) after this much wall-clock time [s]"
    )


class Scene(_Strict):
    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.\-]+$")
    description: str = Field("", max_length=10_000)
    dimension: Literal[1, 2, 3]
    end_time: float = Field(gt=0.0, le=1e4, description="simulated end time [s]")
    effects: list[str] = Field(max_length=32)
    material: Material
    kernel: Kernel = Kernel()
    integrator: Integrator = Integrator()
    geometry: Geometry
    output: Output = Output()
    rest: Rest = Rest()
    limits: Limits = Limits()
    gravity: Gravity | None = None
    dissipation: Dissipation | None = None
    friction: Friction | None = None
    mirror_walls: MirrorWalls | None = None
    bottom_particles: BottomParticles | None = None
    gate: Gate | None = None
    relaxation: Relaxation | None = None
    contact: Contact | None = None
    wall_correction: WallCorrection | None = None

    @model_validator(mode="after")
    def _check(self):
        try:
            pipeline = resolve_pipeline(self.effects)
        except PipelineError as exc:
            raise ValueError(str(exc)) from None
        for name in ("gravity", "dissipation", "friction", "mirror_walls", "bottom_particles", "gate", "relaxation",
                     "wall_correction"):
            if getattr(self, name) is not None and name not in pipeline:
                raise ValueError(f"{name}: parameters given for effect {name!r}, which 'effects' does not name")
        if "gravity" in pipeline and self.gravity is None:
            raise ValueError("gravity: effect 'gravity' is named but its table [gravity] with g is missing")
        if "friction" in pipeline and self.friction is None:
            raise ValueError("friction: effect 'friction' is named but its table [friction] with coefficient is missing")
        named = [e for e in CONTACT_NEEDS if e in pipeline]
        if self.contact is not None and not named:
            raise ValueError("contact: parameters given for the contact effects, which 'effects' does not name")
        for e in named:
            need = CONTACT_NEEDS[e]
            if need and (self.contact is None or getattr(self.contact, need) is None):
                raise ValueError(f"contact.{need}: effect {e!r} is named but [contact] has no {need}")
        if named and self.dimension == 1:
            raise ValueError(f"effects: the contact effects ({', '.join(named)}) need dimension 2 or 3")
        if "gate" in pipeline and self.gate is None:
            raise ValueError("gate: effect 'gate' is named but its table [gate] with open_time is missing")
        if self.gravity is not None:
            if len(self.gravity.g) != self.dimension:
                raise ValueError(f"gravity.g: needs {self.dimension} components (dimension), got {len(self.gravity.g)}")
            if not all(math.isfinite(x) and abs(x) < 1e4 for x in self.gravity.g):
                raise ValueError("gravity.g: components must be finite and below 1e4 m/s^2")
        if self.geometry.velocity is not None:
            if len(self.geometry.velocity) != self.dimension:
                raise ValueError(f"geometry.velocity: needs {self.dimension} components, got {len(self.geometry.velocity)}")
            if not all(math.isfinite(x) and abs(x) < 1e4 for x in self.geometry.velocity):
                raise ValueError("geometry.velocity: components must be finite and below 1e4 m/s")
        if self.kernel.kind != "composite" and self.kernel.derivative == "composite":
            # the composite derivative exists only for the composite kernel
            self.kernel.derivative = "analytic"
        if self.dimension == 1 and self.geometry.kind not in ("column", "cluster"):
            raise ValueError("geometry.kind: 1D scenes support 'column' and 'cluster'")
        from ..contact.domain_check import domain_top_problem  # (needs the layout: assembly.geometry)

        problem = domain_top_problem(self)
        if problem:
            raise ValueError(problem)
        return self

    @property
    def pipeline(self) -> tuple[str, ...]:
        return resolve_pipeline(self.effects)


assert set(KERNELS) == {"composite", "cubic_spline", "wendland_c2", "lucy", "muller"}
