"""Running a scene: the loop that advances the engine and feeds its observers.

This is the one place a scene is run -- by the CLI, the service and the checks -- so
they all see the same phases (settling, gate opening, rest), metrics and logs.
Observers (publisher, recorders) attach here through the engine's observer hook.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .assembly import build_simulation
from .assembly.builder import describe_pipeline
from .engine import metrics as mx
from .engine import stepper as st
from .engine.observer import RunInfo
from .engine.simulation import DivergenceError, Simulation
from .scene.loading import scene_to_toml


#: wall-clock seconds one compiled call of the engine aims at [s]: between two calls the
#: runner looks at cancel, shutdown and the caps, so that is how long they wait at most
#: (plus one step: a call makes at least one)
CHUNK_SECONDS = 0.05


class StepCapReached(RuntimeError):
    """The run made ``limits.max_steps`` steps before its end."""


class ChunkedAdvance:
    """``advance(target)``: advance ``sim`` to simulated time ``target`` [s] in compiled
    calls of a bounded number of steps, sized so that one call takes about
    ``chunk_seconds`` of wall-clock time whatever the scene's step size.

    Between calls: ``should_stop()`` (truthy: return ``False`` at once, the run is left
    where the last call ended), the step cap ``max_steps`` (StepCapReached) and
    ``on_chunk(sim)``. Returns True when ``target`` was reached. The steps are the ones
    a single call would make (the engine's loop state lives in the Simulation), so a
    chunked run is the same run.

    The step count of the next call is ``chunk_seconds`` over the measured wall time of
    one step, grown by at most 4x per call (the first call of a scene may compile, and
    one slow step must not make the next call huge), at least 1.
    """

    def __init__(self, sim: Simulation, *, chunk_seconds: float = CHUNK_SECONDS, should_stop=None,
                 max_steps: int | None = None, on_chunk=None):
        self.sim = sim
        self.chunk_seconds = float(chunk_seconds)
        self.should_stop = should_stop
        self.max_steps = None if max_steps is None else int(max_steps)
        self.on_chunk = on_chunk
        self.steps_per_call = 1
        self.calls = 0
        self.longest_call_s = 0.0  # wall time of the longest call after the first [s]

    def __call__(self, target: float) -> bool:
        sim = self.sim
        advance = type(sim).advance_to  # the class's: an instance may wrap its own with this object
        while sim.time < target:
            if self.should_stop is not None and self.should_stop():
                return False
            k = self.steps_per_call
            if self.max_steps is not None:
                if sim.step >= self.max_steps:
                    raise StepCapReached(f"the run reached limits.max_steps = {self.max_steps} steps "
                                         f"at t = {sim.time:.6g} s, before its end")
                k = min(k, self.max_steps - sim.step)
            s0, t0 = sim.step, _time.perf_counter()
            advance(sim, target, k)
            wall, done = _time.perf_counter() - t0, sim.step - s0
            self.calls += 1
            if self.calls > 1:
                self.longest_call_s = max(self.longest_call_s, wall)
            if done > 0:
                fit = self.chunk_seconds * done / max(wall, 1e-9)
                self.steps_per_call = int(max(1, min(fit, 4 * self.steps_per_call)))
            if self.on_chunk is not None:
                self.on_chunk(sim)
            if done == 0:  # the engine made no step: it is at ``target`` (within its rounding)
                break
        return True


@dataclass
class RunResult:
    status: str  # "done", "failed", "cancelled"
    metrics: dict
    reason: str | None = None
    frames: int = 0
    logs: list = field(default_factory=list)


def run_info(sim: Simulation, scene, run_id: str) -> RunInfo:
    return RunInfo(
        run_id=run_id, scene_name=scene.name, dim=sim.dim, n_particles=sim.n,
        grain_diameter=sim.meta.grain_diameter,
        bottom_positions=sim.bottom.astype(np.float32) if sim.spec.bottom else np.zeros((0, sim.dim), np.float32),
        walls=sim.current_walls(), domain_min=sim.dom_lo.copy(), domain_max=sim.dom_hi.copy(),
        scene_toml=scene_to_toml(scene), pipeline=tuple(sim.meta.pipeline), end_time=scene.end_time,
    )  # fmt: skip


def frame_scalars(sim: Simulation) -> dict:
    e = sim.energy()
    d = sim.meta.grain_diameter
    x = sim.x
    out = {
        "time": sim.time,
        "step": float(sim.step),
        "kinetic_energy": e["kinetic"],
        "potential_energy": e["potential"],
        "internal_energy": e["internal"],
        "work_dissipation": e["work_dissipation"],
        "removed_relaxation": e["removed_relaxation"],
        "unaccounted_energy": e.get("unaccounted", 0.0),
        "max_pressure": float(sim.p.max()) if sim.spec.pressure and sim.n else 0.0,
        "max_speed": float(np.sqrt((sim.v.astype(np.float64) ** 2).sum(axis=1)).max()) if sim.n else 0.0,
        "height": mx.height(x, d),
    }
    if sim.dim > 1:
        out["runout"] = mx.runout(x, d)
    return out


def rest_threshold(sim: Simulation, scene) -> float:
    """Kinetic energy [J] under which the grains count as at rest: thr x N m |g| d."""
    g = float(np.linalg.norm(sim.meta.gravity)) or 9.81
    m = float(sim.params[st.P_MASS])
    return scene.rest.kinetic_threshold * sim.n * m * g * sim.meta.grain_diameter


def collapse_metrics(sim: Simulation, scene, *, came_to_rest, rest_time, gate_time, ke_at_gate, initial) -> dict:
    d = sim.meta.grain_diameter
    x = sim.x.astype(np.float64)
    e = sim.energy()
    out = {
        "scene": scene.name,
        "time": sim.time,
        "steps": sim.step,
        "n_particles": sim.n,
        "came_to_rest": bool(came_to_rest),
        "end_reason": "at_rest" if came_to_rest else "end_time",
        "time_to_rest": rest_time,
        "rest_criterion": f"kinetic energy < {scene.rest.kinetic_threshold:g} N m |g| d "
        f"= {rest_threshold(sim, scene):.4g} J for {scene.rest.duration} s after the gate opened",
        "gate_open_time": gate_time,
        "kinetic_energy_at_gate_opening": ke_at_gate,
        "final_height": mx.height(x, d),
        "initial_height": initial["height"],
        "energy": e,
    }
    if sim.dim > 1:
        front, n_dep = mx.deposit_front(x, d)
        L_i = initial["runout"]
        out.update(
            runout_farthest=mx.runout(x, d), runout_front=front, deposit_grains=n_dep, initial_runout=L_i,
            normalised_runout_farthest=(mx.runout(x, d) - L_i) / L_i,
            normalised_runout_front=(front - L_i) / L_i,
            surface_profile=mx.surface_profile(x, d, float(sim.dom_hi[0])),
        )  # fmt: skip
    return out


def run_scene(
    scene,
    observers=(),
    *,
    run_id: str = "local",
    should_stop=None,
    progress=None,
    sim: Simulation | None = None,
    frame_interval: float | None = None,
    max_steps: int | None = None,
    on_chunk=None,
    chunk_seconds: float = CHUNK_SECONDS,
) -> RunResult:
    """Run ``scene`` to its end time (or to rest after the gate opened).

    observers: objects with on_start/on_frame/on_log/on_end (engine.observer.Observer).
    should_stop: callable returning True to cancel, checked between two compiled calls
    of the engine (each about ``chunk_seconds`` of wall time, ChunkedAdvance) and at
    every frame.
    progress: callable(t [s], end_time [s]) called at every frame.
    max_steps: the run fails when it has made this many steps before its end
    (default: the scene's ``limits.max_steps``).
    on_chunk: callable(sim) after every compiled call (a heartbeat between frames).
    Returns a RunResult; never raises for a diverging run (status "failed").
    """
    sim = sim or build_simulation(scene)
    logs: list = []

    def log(level, msg):
        logs.append((sim.time, level, msg))
        for o in observers:
            o.on_log(sim.time, level, msg)

    info = run_info(sim, scene, run_id)
    for o in observers:
        o.on_start(info)
    log("info", describe_pipeline(scene))
    dt_frame = frame_interval or scene.output.frame_interval
    end = scene.end_time
    gate_time = scene.gate.open_time if sim.meta.gate_index >= 0 else None
    relax_end = None
    if sim.spec.relaxation:
        relax_end = float(sim.params[st.P_RELAX_UNTIL])
    events = sorted(t for t in (gate_time, relax_end) if t is not None and 0 < t < end)
    thr = rest_threshold(sim, scene)
    initial = {"runout": mx.runout(sim.x, sim.meta.grain_diameter) if sim.dim > 1 else 0.0,
               "height": mx.height(sim.x, sim.meta.grain_diameter)}  # fmt: skip
    frames = 0
    below_since = None
    came_to_rest = False
    rest_time = None
    ke_at_gate = None
    status, reason = "done", None
    wall0 = _time.perf_counter()
    cap = scene.limits.max_steps if max_steps is None else max_steps
    advance = ChunkedAdvance(sim, chunk_seconds=chunk_seconds, should_stop=should_stop, max_steps=cap,
                             on_chunk=on_chunk)

    def emit():
        nonlocal frames
        if observers:
            sc = frame_scalars(sim)
            fr = sim.frame(sc)
            for o in observers:
                o.on_frame(fr)
        else:  # no frame to build: the loop below reads the kinetic energy only
            sc = {"kinetic_energy": sim.energy()["kinetic"]}
        frames += 1
        return sc

    try:
        sim.initialise()
        emit()
        k = 1
        while sim.time < end * (1 - 1e-12):
            target = min(k * dt_frame, end)
            for ev in events:
                if sim.time < ev < target:
                    target = ev
            if not advance(target):
                status, reason = "cancelled", "cancelled on request"
                log("warning", f"cancelled at t = {sim.time:.4g} s")
                emit()
                break
            if gate_time is not None and ke_at_gate is None and sim.time >= gate_time:
                ke_at_gate = sim.energy()["kinetic"]
                log("info", f"gate opened at t = {sim.time:.4g} s (kinetic energy {ke_at_gate:.3g} J)")
            if relax_end is not None and sim.time >= relax_end and relax_end in events:
                events.remove(relax_end)
                log("info", f"relaxation removed at t = {sim.time:.4g} s")
            if sim.time + 1e-12 >= k * dt_frame or sim.time >= end:
                k += 1
                sc = emit()
                if progress:
                    progress(sim.time, end)
                ke = sc["kinetic_energy"]
                if gate_time is not None and sim.time >= gate_time and scene.rest.stop_at_rest:
                    if ke < thr:
                        below_since = sim.time if below_since is None else below_since
                        if sim.time - below_since >= scene.rest.duration:
                            came_to_rest = True
                            rest_time = below_since
                            log("info", f"at rest since t = {below_since:.4g} s (KE < {thr:.3g} J)")
                            break
                    else:
                        below_since = None
                if not math.isfinite(ke):
                    raise DivergenceError("non-finite kinetic energy", code=1, step=sim.step, time=sim.time, particle=-1)
                if should_stop is not None and should_stop():
                    status, reason = "cancelled", "cancelled on request"
                    log("warning", f"cancelled at t = {sim.time:.4g} s")
                    break
    except DivergenceError as exc:
        status, reason = "failed", str(exc)
        log("error", reason)
    except StepCapReached as exc:
        status, reason = "failed", str(exc)
        log("error", reason)
        emit()
    if gate_time is None:
        came_to_rest = False
    metrics = collapse_metrics(
        sim, scene, came_to_rest=came_to_rest, rest_time=rest_time, gate_time=gate_time,
        ke_at_gate=ke_at_gate, initial=initial,
    )  # fmt: skip
    metrics["status"] = status
    metrics["reason"] = reason
    metrics["wall_time_s"] = _time.perf_counter() - wall0
    metrics["frames"] = frames
    metrics["engine_calls"] = advance.calls
    metrics["longest_engine_call_s"] = advance.longest_call_s
    if gate_time is None:
        metrics["end_reason"] = "end_time" if status == "done" else status
    for o in observers:
        o.on_end(status, metrics)
    return RunResult(status=status, metrics=metrics, reason=reason, frames=frames, logs=logs)
