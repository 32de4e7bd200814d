"""The hooks are composed from the registry (engine/hooks.py): an effect added by one
module and its registry entry runs in the time loop and in the force pass's pair loop
with no edit of stepper.py or forces.py, each term receives exactly the names it
declares, and the registry refuses a term that asks for a name its hook does not pass."""

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from numba import njit

from sph_service.engine import hooks
from sph_service.engine.effects import EFFECTS
from sph_service.engine.effects.registry import EXTRA_ENV, HOOK_NAMES, PAIR_HOOK, SHARE_HOOK, STEP_HOOKS, check_effect
from sph_service.engine.effects.registry import PARAM_SLOTS, check_term, hook_terms, term_name

ROOT = Path(__file__).resolve().parents[1]

#: a test-only effect, written to a temporary folder and registered through
#: registry.EXTRA_ENV (the registry entry of an effect from another package): hook "step"
#: books TOY_RATE x dt, hook "after_forces" adds TOY_PUSH to every grain's a_0, hook
#: "pair" adds TOY_PAIR to a_0 per listed grain neighbour (its share a_toy)
TOY = '''
from numba import njit

from sph_service.engine.effects.base import Booking, Call, Effect, Field, Param


@njit
def toy_step(acc, A, params, P, dt):
    acc[A[0]] += params[P[0]] * dt


@njit
def toy_push(n, a, params, P):
    for i in range(n):
        a[i, 0] += params[P[1]]


@njit
def toy_pair(k, grain, e0):
    return (k if grain else 0.0), 0.0 * e0, 0.0


def configure(scene, put, ctx):
    put("TOY_RATE", 2.0)
    put("TOY_PUSH", 0.0)
    put("TOY_PAIR", 0.0)


EFFECT = Effect(
    name="toy", description="test only: books TOY_RATE x elapsed time, pushes every grain along axis 0",
    needs=(), fields=(Field("a_toy", ("n", "dim"), "the pair term's share of a_i [m/s^2]"),),
    params=(Param("TOY_RATE", "1/s", "booked per second of simulated time"),
            Param("TOY_PUSH", "m/s^2", "acceleration added to every grain along axis 0"),
            Param("TOY_PAIR", "m/s^2", "acceleration along axis 0 per listed grain neighbour")),
    terms={"step": toy_step, "after_forces": toy_push, "pair": Call(toy_pair, "params[P[2]], grain, e0")},
    booking=(Booking("toy_elapsed", "TOY_RATE x the simulated time (diagnostic)", sign=0),
             Booking("work_toy", "work of the pair term's share", share="a_toy")),
    reference="tests/test_effects_hooks.py", spec_flag="toy", configure=configure,
    describe=lambda scene, ctx: "toy")
'''

#: run in a subprocess with the toy registered: prints what the test checks
DRIVER = '''
import json
import numpy as np
from sph_service.threads import configure_threads
configure_threads()
from sph_service.engine import hooks, layout
from tests._scenes import sim_of

sim = sim_of("column_1d", effects=["gravity", "pressure", "dissipation", "bottom_particles", "relaxation", "toy"], geometry__layers=6)
slot = layout.PARAM_SLOTS["TOY_PUSH"]
sim.initialise()
a0 = sim.a.copy()
sim.params[slot] = 5.0  # a parameter: no recompilation
sim.refresh_forces()
push = (sim.a - a0)[:, 0]
sim.params[slot] = 0.0
sim.refresh_forces()
sim.params[layout.PARAM_SLOTS["TOY_PAIR"]] = 0.5  # hook "pair": 0.5 m/s^2 per grain neighbour
sim.refresh_forces()
share = sim.a_toy[:, 0].copy()
pair = (sim.a - a0)[:, 0]
grains = [int((sim._near[i, :sim._near_n[i]] >= 0).sum()) for i in range(sim.n)]
sim.params[layout.PARAM_SLOTS["TOY_PAIR"]] = 0.0
sim.refresh_forces()
sim.advance_to(0.01, max_steps=40)
print(json.dumps({"spec_toy": sim.spec.toy, "hooks": hooks.HOOKS,
                  "push_min": float(push.min()), "push_max": float(push.max()), "steps": sim.step,
                  "time": sim.time, "elapsed": sim.energy()["toy_elapsed"], "share": share.tolist(),
                  "pair": pair.tolist(), "grains": grains, "still": float(abs(sim.a_toy).max())}))
'''


def test_a_registered_effect_runs_with_no_edit_of_the_stepper(tmp_path):
    """The toy effect (TOY above: one module, its registry entry through the environment)
    is compiled into the time loop by its switch: its "after_forces" term adds TOY_PUSH =
    5 m/s^2 to every grain's a_0 (to round-off of a ~10 m/s^2 sum: 1e-12), and its "step"
    term books TOY_RATE dt per step: 2 x the simulated time, exactly (scaling by 2 is
    exact, and the clock sums the same dt in the same order). Its "pair" term runs in
    forces.grain_forces (no edit there either) once per listed pair: its share a_toy is
    0.5 m/s^2 times the grain's listed grain neighbours, exactly (sums of 0.5 are exact),
    and a_0 grows by the same to round-off of the ~10 m/s^2 sum (1e-12)."""
    (tmp_path / "toy_effect.py").write_text(TOY, encoding="utf-8")
    env = {**os.environ, EXTRA_ENV: "toy_effect",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", DRIVER], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["spec_toy"] is True
    assert ["toy"] in got["hooks"]["step"] and ["toy"] in got["hooks"]["after_forces"]
    assert abs(got["push_min"] - 5.0) < 1e-12 and abs(got["push_max"] - 5.0) < 1e-12, got
    assert got["steps"] > 0 and got["time"] > 0.0
    assert got["elapsed"] == 2.0 * got["time"], got
    assert ["toy"] in got["hooks"]["pair"]
    assert max(got["grains"]) > 0  # some grain has grain neighbours (the check can fail)
    assert got["share"] == [0.5 * k for k in got["grains"]], got
    assert max(abs(p - 0.5 * k) for p, k in zip(got["pair"], got["grains"])) < 1e-12, got
    assert got["still"] == 0.0  # TOY_PAIR = 0 again: a parameter, no recompilation


def test_stepper_and_force_pass_call_no_per_step_term_by_name():
    """stepper.py and forces.py reach the effects' per-step terms (and the per-grain
    force share) only through the composed hooks (an effect added needs no line there)."""
    src = (ROOT / "sph_service/engine/stepper.py").read_text() + (ROOT / "sph_service/engine/forces.py").read_text()
    for e in EFFECTS.values():
        for hook in STEP_HOOKS + (SHARE_HOOK, PAIR_HOOK):
            for term in hook_terms(e, hook):
                name = term_name(term)
                assert not re.search(rf"\b{name}\b", src), f"{e.name}: {hook} term {name} is called by name"
    for gone in ("move_walls", "move_gate", "bottom_pressure", "bottom_excess", "walls_power", "contact_pass",
                 "spin_kicks", "correction_share", "pair_form_excess", "gate_removal_energy", "wall_sites_work",
                 "dissipation_pair", "friction_pair", "boundary_rigid_velocity"):  # fmt: skip
        assert not re.search(rf"\b{gone}\(", src), gone


def test_each_term_is_called_with_its_arguments_as_written():
    """Each hook lists the effects that declare a term for it, and the time loop composed
    for a scene calls each term that is on, and no other, with its arguments as the
    effect writes them over the loop's names (P, A, B replaced by their literals): the
    same call as a hand-written one, no argument copies (hooks.py docstring)."""
    from sph_service.engine.effects.base import Call

    for h in STEP_HOOKS + (SHARE_HOOK,):
        named = {n for names in hooks.HOOKS[h] for n in names}
        assert named == {n for n, e in EFFECTS.items() if h in e.terms}, h
        groups = hooks.GROUPS[h]
        on = tuple(k % 2 == 0 for k in range(len(groups)))  # every other term on
        bk = tuple((k, -1) for k in range(len(groups)))
        calls = hooks.term_calls(h, on, bk, {"t": "t_new"})
        assert len(calls) == sum(on)
        for call in calls:
            k = int(call.split("(", 1)[0].rsplit("_", 1)[1])
            assert on[k] and call.startswith(f"_hook_{h}_{k}("), call
            assert not re.search(r"\b[PAB]\b", call), call  # replaced by literals
    # a worked case: the gate's "step" term at the marker of stepper.py (t = t_new)
    k = hooks.HOOKS["step"].index(("gate",))
    on = tuple(i == k for i in range(len(hooks.GROUPS["step"])))
    gi = PARAM_SLOTS["GATE_INDEX"]
    want = (f"_hook_step_{k}(walls, int(params[{gi}]), t_new, params[{gi + 1}], params[{gi + 2}], params[{gi + 3}], "
            "dom_hi[VERT])")  # fmt: skip
    assert hooks.term_calls("step", on, ((),) * len(on), {"t": "t_new"}) == [want]
    assert isinstance(EFFECTS["gate"].terms["step"], Call)
    assert hooks.HOOKS["step"] == (("mirror_walls",), ("gate",))
    assert ("tangential_spring", "rolling_resistance", "restitution") in hooks.HOOKS["after_forces"]


def test_every_name_a_term_may_use_is_a_name_of_the_time_loop():
    """registry.HOOK_NAMES lists names that stepper.advance defines (its arguments, its
    locals, the closure constants it names) or that every marker of the hook gives
    (``force_share_terms(pa0=...)``): a term using any of them compiles."""
    import ast
    import inspect
    import textwrap

    from sph_service.engine import stepper

    consts = stepper.make_stepper.__wrapped__.__code__.co_consts
    code = next(c for c in consts if getattr(c, "co_name", "") == "advance")
    defined = set(code.co_varnames)  # arguments and locals
    closure = set(code.co_freevars)  # the constants of make_stepper it names
    tree = ast.parse(textwrap.dedent(inspect.getsource(stepper.make_stepper)))
    markers = hooks._markers(tree)
    for h, names in HOOK_NAMES.items():
        if h == PAIR_HOOK:
            continue  # (test_pair_terms_are_composed_into_the_force_pass)
        sites = [set(site) for _, _, hook, site, _ in markers if hook == h]
        assert sites, f"no marker of hook {h!r} in stepper.advance"
        given = set.intersection(*sites)
        missing = sorted(n for n in names if n not in defined | closure | given)
        assert not missing, (h, missing)
    # the per-grain hook runs inside the parallel loop: no structure (numba 5872/7135)
    assert not HOOK_NAMES[SHARE_HOOK] & {"grains", "bnd", "cells", "work", "ctl", "cont"}


def test_a_term_asking_for_a_name_its_hook_does_not_pass_is_refused():
    @njit
    def bad_step(walls, dt, velocity_of_the_moon):
        return 0.0

    broken = dataclasses.replace(EFFECTS["gate"], terms={"step": bad_step})
    with pytest.raises(ValueError, match="takes velocity_of_the_moon, which hook 'step' does not pass"):
        check_effect(broken)
    # the per-grain hook of the parallel force loop passes plain arrays only, no structure
    share = dataclasses.replace(EFFECTS["wall_correction"], terms={SHARE_HOOK: njit(lambda grains: 0.0)})
    with pytest.raises(ValueError, match="takes grains"):
        check_effect(share)
    with pytest.raises(ValueError, match="not 'module:name'"):
        check_effect(dataclasses.replace(EFFECTS["gate"], terms={"step": "no_colon"}))
    with pytest.raises(ValueError, match="not a numba function"):
        check_term(EFFECTS["gate"], "step", lambda *a: 0.0)
    with pytest.raises(ValueError, match="term_when"):
        check_effect(dataclasses.replace(EFFECTS["gate"], term_when={"no_such_hook": lambda spec: True}))


def test_hook_switches_follow_the_spec_and_the_booked_shares():
    """(on, bk): a term is on when any of its effects is and its term_when holds; bk
    gives, per booking of the effect, the place of its share in the stepper's books
    (layout.booked_shares)."""
    from sph_service.engine import layout
    from sph_service.engine.continuity import CONTINUITY
    from sph_service.engine.kernels import DERIV_ANALYTIC, DERIV_COMPOSITE

    spec = layout.StepperSpec(dim=2, kernel=0, derivative=DERIV_COMPOSITE, pressure=True, walls=True, bottom=True,
                              dissipation=True)  # fmt: skip
    assert hooks.HOOKS["after_forces"][:5] == (("mirror_walls",), ("mirror_walls",), ("bottom_particles",), ("pressure",),
                                             ("gate",))  # the walls' power, then the wall sites' work (a tuple of two)
    on, bk = hooks.hook_switches("after_forces", spec)
    shares = [f for f, _ in layout.booked_shares(spec)]
    assert on == (True, False, True, False, False, False)  # no wall sites asked for; the pair form: analytic only
    assert bk[2] == (shares.index("a_bnd"), shares.index("a_bexcess"))  # bottom_particles' two bookings
    analytic = dataclasses.replace(spec, derivative=DERIV_ANALYTIC, gate=True, restitution=True)
    sites = hooks.hook_switches("after_forces", dataclasses.replace(spec, wall_sites=True))[0]
    assert sites[:2] == (True, True)  # the wall sites' work: only where the scene asks for them
    on, bk = hooks.hook_switches("after_forces", analytic)
    assert on == (True, False, True, True, True, True)  # no wall sites with a gate (their Call's own when)
    assert bk[3] == ([f for f, _ in layout.booked_shares(analytic)].index("a_pform"),)
    # the gate's removal energy: density summation only
    assert hooks.hook_switches("after_forces", dataclasses.replace(analytic, density=CONTINUITY))[0][4] is False
    assert hooks.hook_switches("step", spec)[0] == (True, False)  # walls move; no gate
    on, bk = hooks.hook_switches(SHARE_HOOK, dataclasses.replace(spec, wall_correction=True))
    shares = [f for f, _ in layout.booked_shares(dataclasses.replace(spec, wall_correction=True))]
    assert on == (True,) and bk == ((shares.index("a_wcorr"),),)


def _loop_with_a_marker():
    """A closure with a hook marker, as stepper.make_stepper's time loop has."""
    from sph_service.engine.stepper import step_terms

    k = 3

    def loop(x):
        y = x + k
        step_terms(t=x, fac=1.0)
        return y

    return loop


def test_compose_replaces_the_markers_and_refuses_a_source_that_was_not_compiled():
    """hooks.compose re-makes a closure from its source with the markers replaced (here
    by nothing: no term of hook "step" is on), keeping its closure constants; the
    marker itself refuses to run; a source that no longer matches the compiled function
    (a line inserted above it: the file edited since import) is refused."""
    import inspect

    from sph_service.engine import layout

    loop = _loop_with_a_marker()
    spec = layout.StepperSpec(dim=1, kernel=0, derivative=0)
    assert hooks.compose(loop, spec)(1.0) == 4.0
    with pytest.raises(RuntimeError, match="replaced by engine/hooks.compose"):
        loop(1.0)
    lines = hooks.file_lines(inspect.getsourcefile(loop))
    first = loop.__code__.co_firstlineno
    shifted = lines[: first - 1] + ["\n"] + lines[first - 1:]
    with pytest.raises(RuntimeError, match="differs from its compiled code"):
        hooks.compose(loop, spec, source=shifted)


def test_check_effect_covers_every_hook_of_every_effect():
    """registry.check_effect checks each term at each hook the engine calls: at the
    composed hooks the names its arguments use, at hook "body" its arity; the shipped
    effects pass, and a term that breaks either is refused, naming the effect and hook."""
    from sph_service.engine.effects.registry import BODY_HOOK

    hooks_used = {h for e in EFFECTS.values() for h in e.terms}
    assert set(STEP_HOOKS) | {SHARE_HOOK, BODY_HOOK} <= hooks_used
    for e in EFFECTS.values():
        check_effect(e)  # raises on a bad term
    bad_body = dataclasses.replace(EFFECTS["gravity"], terms={BODY_HOOK: njit(lambda a, i, params: None)})
    with pytest.raises(ValueError, match="effect 'gravity': term 'body' takes 3 arguments"):
        check_effect(bad_body)
    for hook in STEP_HOOKS + (SHARE_HOOK,):
        from sph_service.engine.effects.base import Call

        broken = dataclasses.replace(EFFECTS["gate"], terms={hook: Call(njit(lambda x: None), "P[k]")})
        with pytest.raises(ValueError, match=f"term '{hook}'"):
            check_effect(broken)
    # hook "pair": names of the pair loop only, and params[] in constant parts only
    diss = EFFECTS["dissipation"]
    with pytest.raises(ValueError, match="term 'pair' .* takes dt, which hook 'pair' does not pass"):
        check_effect(dataclasses.replace(diss, terms={PAIR_HOOK: Call(njit(lambda a, b: None), "g_, dt")}))
    with pytest.raises(ValueError, match="uses params beside a pair quantity"):
        check_effect(dataclasses.replace(diss, terms={PAIR_HOOK: Call(njit(lambda a: None), "params[s]")}))
    check_effect(dataclasses.replace(diss, terms={PAIR_HOOK: Call(njit(lambda a: None), "g_ * abs(params[P[0]])")}))


def test_pair_terms_are_composed_into_the_force_pass():
    """Hook "pair": forces.grain_forces is written for the scene (hooks.pair_forces):
    each term that is on is called per pair with its arguments as written (P replaced by
    literals), the constant parts of its arguments (over params[]) computed once per
    call of the time loop (pair_c), its sums stored in its booked share and added to a_i
    in registry order; a term that is off leaves no call. The names the hook lists are
    grain_forces' own (arguments and locals)."""
    from sph_service.engine import forces, layout
    from sph_service.engine.effects.registry import PAIR_CONSTANT_NAMES
    from sph_service.engine.kernels import DERIV_COMPOSITE

    code = forces.grain_forces.__code__
    missing = sorted(HOOK_NAMES[PAIR_HOOK] - PAIR_CONSTANT_NAMES - set(code.co_varnames))
    assert not missing, missing
    assert hooks.HOOKS[PAIR_HOOK] == (("dissipation",), ("friction",))
    spec = layout.StepperSpec(dim=2, kernel=0, derivative=DERIV_COMPOSITE, pressure=True, walls=True, bottom=True,
                              dissipation=True, friction=True)  # fmt: skip
    consts, terms = hooks.pair_parts(spec)
    P = layout.PARAM_SLOTS
    # mu h c_s and the friction's constants, as the stepper wrote them before (same operations)
    assert consts == (f"params[{P['MU']}] * params[{P['H']}] * params[{P['C']}]", f"params[{P['FRICTION']}]",
                      f"params[{P['WALL_FRICTION']}]", f"params[{P['SLIP_SPEED']}]",
                      f"6.0 * params[{P['CU']}] * params[{P['D']}] / params[{P['C']}]")  # fmt: skip
    shares = [f for f, _ in layout.booked_shares(spec)]
    assert terms == ((0, "g_, vdx, inv_den, pair_c[0], e0, e1, e2", shares.index("a_diss")),
                     (1, "grain, s, pair_c[1], pair_c[2], abs(gf), vi0, vi1, vi2, vj0, vj1, vj2, e0, e1, e2, "
                      "pair_c[3], pair_c[4], bsrc, bwall, walls", shares.index("a_fric")))  # fmt: skip
    assert hooks.pair_structure(spec) == (True, True)
    params = [float(k + 1) for k in range(layout.N_PARAMS)]
    got = hooks.pair_constants(spec, params)
    want = (params[P["MU"]] * params[P["H"]] * params[P["C"]], params[P["FRICTION"]], params[P["WALL_FRICTION"]],
            params[P["SLIP_SPEED"]], 6.0 * params[P["CU"]] * params[P["D"]] / params[P["C"]], 0.0)  # fmt: skip
    assert got == want
    friction_only = dataclasses.replace(spec, dissipation=False)
    assert [k for k, _, _ in hooks.pair_parts(friction_only)[1]] == [1]
    assert hooks.pair_structure(friction_only) == (True, False)  # no vdx: the boundary velocities are not read
    none = dataclasses.replace(friction_only, friction=False)
    assert hooks.pair_parts(none) == ((), ()) and hooks.pair_structure(none) == (False, False)
    assert hooks.pair_constants_source(none) == "(0.0,)"
    # each composition is its own numba cache entry (its key is a closure constant)
    keys = {hooks.pair_forces(s)[1] for s in (spec, friction_only, none)}
    assert len(keys) == 3
    gf, key = hooks.pair_forces(spec)
    assert gf.py_func.__closure__[0].cell_contents == key
    from numba.core.caching import FunctionCache

    assert isinstance(gf._cache, FunctionCache)  # numba's disk cache (a source file it can locate)
    assert gf.py_func.__code__.co_filename == code.co_filename and gf.py_func.__qualname__ == "grain_forces"


def test_no_module_of_the_package_is_over_500_lines():
    """Issue 14: no module of sph_service/ over 500 lines."""
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "sph_service").rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 500}  # fmt: skip
    assert not long, long
