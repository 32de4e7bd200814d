"""The observer hook of a run: what the engine hands to publishers and recorders.

A run calls its observers at a fixed interval of simulated time (``frame_interval``,
seconds) and on log lines and at the end. Observers never change the engine state;
they receive copies (float32 arrays that they may keep).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Wall:
    """A plane wall perpendicular to a horizontal axis, drawn as a segment.

    axis: index of the horizontal axis the wall is perpendicular to (0 = x; 0 or 1
    in 3D, where the last axis, z, is vertical).
    position: coordinate of the wall plane along ``axis`` [m].
    side: +1 if grains are on the + side of the plane, -1 otherwise.
    y_min, y_max: vertical extent drawn for the wall [m] (the gate's lower edge rises
    when it is lifted).
    name: "left", "right", "gate", ...
    """

    axis: int
    position: float
    side: int
    y_min: float
    y_max: float
    name: str


@dataclass(frozen=True)
class RunInfo:
    """Constant description of a run, given to observers once at the start.

    dim: spatial dimension D (1, 2 or 3).
    n_particles: number of real (moving) grains.
    grain_diameter: d [m]; draw grains with radius d/2.
    bottom_positions: (Nb, D) float32 centres of the fixed bottom particles [m].
    walls: the walls at the start of the run (the gate included while closed).
    domain_min, domain_max: (D,) bounding box of the domain [m].
    scene_toml: the resolved scene, as TOML text.
    pipeline: names of the effects that run, in order.
    """

    run_id: str
    scene_name: str
    dim: int
    n_particles: int
    grain_diameter: float
    bottom_positions: np.ndarray
    walls: tuple[Wall, ...]
    domain_min: np.ndarray
    domain_max: np.ndarray
    scene_toml: str
    pipeline: tuple[str, ...]
    end_time: float


@dataclass(frozen=True)
class Frame:
    """A snapshot of the grains at one instant.

    time: simulated time t [s]; step: step count since the start.
    positions, velocities: (N, D) float32 [m], [m/s]; density: (N,) float32
    [kg/m^3] (in 2D mass is per unit thickness, density stays kg/m^3);
    pressure: (N,) float32 [Pa].
    ids: (N,) int32 stable grain ids (the engine reorders grains in memory).
    scalars: named scalar series at this instant (time [s], kinetic_energy [J],
    max_pressure [Pa], runout [m], ...).
    walls: the walls at this instant (the gate disappears once removed).
    """

    time: float
    step: int
    positions: np.ndarray
    velocities: np.ndarray
    density: np.ndarray
    pressure: np.ndarray
    ids: np.ndarray
    scalars: dict[str, float] = field(default_factory=dict)
    walls: tuple[Wall, ...] = ()


class Observer(Protocol):
    """What a run calls. Every method must return quickly (a slow sink buffers)."""

    def on_start(self, info: RunInfo) -> None: ...

    def on_frame(self, frame: Frame) -> None: ...

    def on_log(self, time: float, level: str, message: str) -> None: ...

    def on_end(self, status: str, metrics: dict) -> None: ...
