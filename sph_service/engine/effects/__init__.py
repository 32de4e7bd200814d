"""The physical effects a scene can name: one module per effect, one registry.

Each module (pressure, dissipation, friction, gravity, mirror_walls, bottom_particles,
gate, relaxation, wall_correction) defines ``EFFECT``, an :class:`~.base.Effect` holding

* ``params``: its numeric parameters with units (slots of the flat ``params`` array,
  stepper arguments: changing one does not recompile);
* ``fields``: the arrays it allocates, any shape, ``("n", "dim")``, ``("n",)``,
  ``("n", K)`` or ``("n", K, "dim")``; ``permute=True`` fields travel with their grain
  into cell order (the stepper's one permutation loop), ``state=True`` ones are saved;
* ``terms``: its compiled (numba) pair or per-grain functions, by hook name, and its
  per-step calls (:class:`~.base.Call`, written into the time loop by engine/hooks.py);
* ``booking``: its entries of the energy budget (``acc[]``), e.g. the work of its force
  share, which the stepper's one kick loop books;
* ``reference``: the plain function in :mod:`sph_service.testing.reference` its terms
  are tested against; ``configure`` (scene -> params) and ``describe`` (one line of
  the printed pipeline).

The registry (:mod:`.registry`) lists the modules in engine order and derives from
them the scene check, the StepperSpec switches, the params and acc layouts, the
allocation, the printed pipeline and docs/effects.md. A test fails when an entry lacks
any attribute, or when docs/effects.md is stale.

How the stepper composes them
-----------------------------
Each effect's StepperSpec switch is a compile-time constant (stepper.make_stepper), so a
disabled effect's terms are absent from the compiled loop. Its terms are module-level
njit functions (numba's cache key hashes a closure's contents, and a dispatcher's hash
differs from one process to the next: no closures over dispatchers). At the hooks:

* per step -- ``"step"`` (walls move, the gate opens), ``"after_density"`` (the bottom
  row's fit), ``"after_forces"`` (the walls' power, the bottom row's and the pair form's
  booked shares, the gate's removal energy, the contact pass), ``"kick"`` (the angular
  velocity's half kicks) -- and per grain in the force loop, ``"force_share"`` (the wall
  correction's share): **generated source** (engine/hooks.py). A term is a
  :class:`~.base.Call`, a function and its arguments written over the time loop's names
  (registry.HOOK_NAMES; P, A, B the literal slot tuples); hooks.compose rewrites the
  stepper's time loop for the scene, each hook's marker (``after_forces_terms(t=t,
  fac=1.0)``) replaced by the calls of the terms that are on, exactly as a hand-written
  call. Same file, line numbers and closure as the written loop; numba's cache keys the
  result by its bytecode.
* ``"pair"`` (dissipation, friction), per pair in the force pass: **generated source**
  too (hooks.pair_forces): forces.grain_forces is a template whose markers (one before
  the pair loop, one at the accumulation site in it, one after it) become, per term that
  is on, its three sums, ``q0, q1, q2 = term(<its arguments>)`` added to them per pair,
  and after the loop the sums stored in the effect's booked share (``books[B]``) and
  added to a_i in registry order -- the code the hand-written switches (DISS, FRICTION)
  gave, bit for bit (benchmarks/engine_bits.py: identical to c3e2e9c on all six scenes).
  A term's arguments are written over the pair's shared quantities
  (registry.PAIR_QUANTITIES: g_, gf, e0..e2, vdx, inv_den, the velocities, grain or
  boundary, ...) and grain_forces' arrays (registry.HOOK_NAMES["pair"]); their constant
  parts over ``params`` (``params[P[0]] * params[P[2]] * params[P[3]]``: dissipation's mu
  h c_s) are evaluated once per call of the time loop, before any loop, and reach the
  pair loop in the tuple ``pair_c`` (registry.constant_parts; check_term refuses
  ``params`` beside a pair quantity). vdx and inv_den are computed, and the boundary
  particles' velocities read, only where a term that is on uses them (STRUCT's VDX);
  the velocities only where one uses a velocity (VEL). Each composition is its own
  numba cache entry: the composed function closes over a digest of its source, and the
  stepper over the same key.
* ``"body"`` (gravity): registry.body_terms, a composed njit function, ``inline="always"``,
  switched by a constant tuple (per grain, over plain arrays and scalars only).

Measured (serial twin, the 8-grain column of ``python benchmarks/step_cost.py --ref
6df44f4``: the loop's fixed cost per step; NRT: the atomic reference-count calls in the
optimised LLVM of a fresh compilation, static count, ``python
benchmarks/stepper_refcounts.py --ref 6df44f4``):

=====================================================  ===========  ==================================
form of the per-step hooks                             NRT inc/dec  ns per step, new vs 6df44f4 (load)
=====================================================  ===========  ==================================
hand-written calls (6df44f4)                           136 / 277    --
terms taking the named structures, not inlined          370 / 631    1900-3100 vs 1000-1700 (arch5)
(arch5, f60d294)
composed njit functions, inline, run-time ``on[k]``     276 / 521    5565, 5893 vs 3738, 3854 (2.6-3.5)
the same, specialised to the switches (no branch)       238 / 483    1658, 1929 vs 1151, 1492 (4.9)
generated source (this)                                 124 / 265    1899 best of 4 vs 2252 (4-5)
=====================================================  ===========  ==================================

Hook "pair", measured both ways (today's switches: c3e2e9c, where forces.grain_forces
called dissipation_pair and friction_pair under DISS and FRICTION; composed: generated
source, this). The machine was shared (2 cores, load 3.3-5.3 throughout), so these are
provisional; each command reruns them, the quotable ones come from an idle machine:

===============================================  ==========================================  =============
figure (command; load at start -> end)            composed / switches (best of the rounds)    verdict
===============================================  ==========================================  =============
bits: ``benchmarks/engine_bits.py`` (6 scenes)    48 of 48 arrays identical                   identical
NRT inc/dec, serial stepper, fresh compilation    column_1d 135/274 vs 136/277; friction      no more
(stepper_refcounts.py's method)                   scene 155/317 vs 157/323; no call left to
                                                  grain_forces or a pair term (inlined)
cold compile, CPU s (``cpu_ab.py --cold``,        median 24.2 (23.4-24.7) vs 24.9             same
3 rounds; 3.9 -> 4.6)                             (22.6-28.4): 1.03 best over best
cold compile, wall (``engine.py --sizes 1000      0.98 (4.5 -> 5.3), 1.30 (3.3 -> 3.7):       noise
--threads 1 --repeats 1 --no-column
--compare-ref c3e2e9c --rounds 2``)              spread 1.7-1.9 per side
8-grain column, ns per step (``step_cost.py       0.93 (5.0 -> 4.5), 0.90 (3.6 -> 3.3)        not slower
--ref c3e2e9c --rounds 4``)
10^4 tank / frictional flow, 1 thread, CPU ns     1.003 / 0.973 (spread 1.10 / 1.04 new,      not slower
per particle-step (``cpu_ab.py --ref c3e2e9c      1.08 / 1.43 ref)
--rounds 5``; 4.6 -> 4.9)
``engine.py --quick --no-jit --compare-ref        10^3..10^5 x 1, 2 threads: 0.98-1.17,       noise (wall
c3e2e9c --rounds 2`` (3.9 -> 3.6); the paper's    column 1.33 (0.4 s vs 0.5 s); the run      time under
column                                            before (5.3 -> 4.2, the version below)     load)
                                                  gave 0.70-0.92 (1 thread; 10^3) and 0.54
===============================================  ==========================================  =============

A first composition passed the ``books`` tuple into grain_forces, which stored each
term's sums there itself: the same run gave 1.15 / 1.16 at 2 threads (10^4, 10^5), so
grain_forces now returns the sums (a tuple) and the time loop stores them
(``pair_store_terms()``), as the hand-written loop did. Kept: the composed hook (no
figure measurably slower; the wall-time A/Bs under this load swing by 15-30 % between
runs in both directions). Re-run by the lead on the idle machine (commit 779db2a, the
composed hook alone; load 1.0 -> 1.0, benchmarks/results/pair_hook_cpu_ab.json and
pair_hook_cpu_ab_cold.json): ``cpu_ab.py --ref c3e2e9c --rounds 3``: 10^4 tank 1.022,
frictional flow 0.987 (spread <= 1.03 per side); ``--cold``: 0.98 (19.5 s vs 19.9 s of
CPU). No figure is 5 % slower.

Each argument a numba-inlined function receives is a copy (an atomic increment and
decrement per array and call) that numba's pruning removes only where no call or branch
separates it from its last use; the structures (~70 arrays) made that ~1 us per step.
The figures under load are provisional (benchmarks/step_cost.py --ref 6df44f4 on an
idle machine gives the quotable ones). Per-grain fields that move with their grains are
one tuple of ``(n, k)`` views (float and int), permuted by one loop; force shares to be
booked are one tuple, booked by one kick (integrate.kick_component, at most
layout.MAX_BOOKS).

How to add an effect (a worked example)
---------------------------------------
Grain rotation, say: an angular velocity per grain, driven by the torque of the
tangential pair forces.

1. ``effects/rotation.py``::

       @njit(cache=True, inline="always")
       def torque_pair(e0, e1, e2, f0, f1, f2, half_d):
           # -(d/2) e_ij x f_t,ij: grain i's angular acceleration contribution (a
           # contact law: called by the contact pass, engine/contact.py, by name)
           ...

       EFFECT = Effect(
           name="rotation", description="angular velocity per grain (torque of friction)",
           needs=("friction",),
           fields=(Field("omega", ("n", "rot"), "angular velocity [rad/s]", permute=True, state=True),
                   Field("alpha", ("n", "rot"), "angular acceleration [rad/s^2]", state=True)),
           params=(Param("INERTIA", "kg m^2", "moment of inertia of a grain (2/5 m r^2 for a sphere)"),),
           terms={"contact_law": torque_pair,
                  "kick": Call("sph_service.engine.contact:spin_kicks", "cont, n, dt, fac, params")},
           booking=(Booking("work_torque", "work of the torques", share=""),),
           reference="sph_service.testing.reference.rotation_reference",
           spec_flag="rotation", configure=configure, describe=describe)

   ``omega`` (shape ``(n, 1)`` in 2D, ``(n, 3)`` in 3D: a new shape symbol such as
   ``rot`` goes into base.SHAPE_SYMBOLS and the shape mapping of Simulation.__init__)
   is permuted with its grain because it says ``permute=True``; nothing else has to
   know. (Inserting a module changes the params[]/acc[] slots after it: bump
   simulation.STATE_VERSION.)
2. Add the module to ``registry._MODULES`` (its place is its order in the step). Its
   ``spec_flag`` becomes a ``bool`` switch of layout.StepperSpec (default False; the
   class is made from the registry). Its params get slots (``layout.P_<NAME>`` via ``PARAM_SLOTS``), its fields are
   allocated, its booking gets an acc[] slot and an energy() key, its line appears in
   the printed pipeline and in docs/effects.md: nothing else to edit for those.
3. Its terms at the composed hooks need no other edit either: the half kick of the
   angular velocity, say, is ``terms={"kick": Call(spin_kicks, "cont, n, dt, fac,
   params")}`` (``spin_kicks`` a module-level njit function, ``cont`` the contact state,
   ``fac`` relaxation's factor; a hook "kick" term returns the kinetic energy that factor
   removed [J]), and the stepper calls it at both half kicks (engine/hooks.py writes the
   call into the time loop; registry.HOOK_NAMES lists the names an argument list may
   use, ``P``/``A``/``B`` give the effect's params[] slots (its own, then those it
   ``reads``), acc[] slots and booked shares' places as literals; ``term_when`` limits a
   term to some variants, e.g. density summation). A per-grain body force (hook
   ``body``, ``term(a, i, params, slot, dim)``; gravity): registry.body_terms composes
   it. A pair term (hook ``pair``, per pair of the force pass) is a Call too, returning
   grain i's three acceleration components from the pair [m/s^2] over the pair's names
   (registry.PAIR_QUANTITIES), e.g. a cohesion law ``terms={"pair": Call(cohesion_pair,
   "grain, e0, e1, e2, r2, params[P[0]]")}``; its sums go to a_i and to the share of its
   first Booking with one (``share="a_cohesion"``), with no edit of forces.py
   (tests/test_effects_hooks.py: a test-only pair term). A force share to be booked
   needs no code: a Booking with
   ``share="a_<name>"`` is booked by the kick. A contact table keyed by grain ids
   (shape ``("n", K)`` of ids, ``("n", K, "dim")`` of spring elongations, both
   ``permute=True``) survives the neighbour-list rebuild because it is keyed by
   ``ids``, not by list position, and the permutation into cell order because the
   permutation loop moves every ``permute=True`` field. An effect from another package
   registers through ``SPH_SERVICE_EFFECTS=pkg.module`` (registry.EXTRA_ENV;
   tests/test_effects_hooks.py runs a test-only effect so, with no edit of the engine).
4. Add the plain reference to sph_service.testing.reference and a test comparing them;
   ``python -m sph_service.engine.effects --markdown`` regenerates docs/effects.md.
"""

from .base import Booking, Call, Effect, Field, Param
from .registry import (
    ACC_SLOTS,
    EFFECTS,
    N_ACC,
    N_PARAMS,
    ORDER,
    PARAM_SLOTS,
    PipelineError,
    bookings_for,
    fields_for,
    markdown_table,
    resolve_pipeline,
    spec_flags,
)

__all__ = ["ACC_SLOTS", "EFFECTS", "N_ACC", "N_PARAMS", "ORDER", "PARAM_SLOTS", "Booking", "Call", "Effect", "Field",
           "Param", "PipelineError", "bookings_for", "fields_for", "markdown_table", "resolve_pipeline",
           "spec_flags"]  # fmt: skip
