"""The registry of effects: one entry per module of this package, in engine order.

It drives (nothing else lists effects):

* the scene's pipeline check (:func:`resolve_pipeline`, used by the scene schema);
* the compiled structure (:func:`spec_flags`: each effect's StepperSpec switch);
* the ``params`` layout (:data:`PARAM_SLOTS`: the core parameters, then each effect's,
  in registry order; a new effect's parameters append);
* allocation (:func:`fields_for`: only the named effects' fields, by their shapes);
* the energy budget (:func:`bookings_for`);
* the hooks of the time loop and of the force pass's pair loop (engine/hooks.py composes
  them from :data:`HOOK_NAMES` and each effect's ``terms``; :func:`check_term`);
* the per-grain body-force hook of the force pass (:data:`body_terms`, composed over
  every effect's ``"body"`` term; the stepper calls it with :func:`body_switches`);
* the printed pipeline (assembly.builder.describe_pipeline) and docs/effects.md
  (:func:`markdown_table`, ``python -m sph_service.engine.effects --markdown``).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os

from ..jit import njit

from . import bottom_particles, dissipation, friction, gate, gravity, mirror_walls, pressure, relaxation
from . import restitution, rolling_resistance, rotation, tangential_spring
from . import wall_correction
from .base import Booking, Call, Effect, Field, Param

#: the order in which the engine applies effects within a step
_MODULES = (mirror_walls, bottom_particles, pressure, dissipation, friction, gravity, relaxation, gate)
#: the contact effects (issue 12) and the wall correction (issue 13), appended so that the
#: slots above keep their places
_MODULES += (rotation, tangential_spring, rolling_resistance, restitution, wall_correction)
#: effects from other modules, appended after the shipped ones (their slots after all
#: of theirs): ``SPH_SERVICE_EFFECTS=pkg.mod1,pkg.mod2`` (tests/test_effects_hooks.py
#: registers a test-only effect so)
EXTRA_ENV = "SPH_SERVICE_EFFECTS"
_MODULES += tuple(importlib.import_module(m) for m in os.environ.get(EXTRA_ENV, "").split(",") if m.strip())

# --- the composed hooks (engine/hooks.py) -----------------------------------------------
#: the per-step hooks, in the order of a step: "step" before the drift (walls move, the
#: gate opens), "after_density" after the density pass (the bottom row's fit),
#: "after_forces" after the force pass (the walls' power, the bottom row's and the pair
#: form's booked shares, the gate's removal energy, the contact pass), "kick" after each
#: half kick of u (the angular velocity's; a term returns the rotational kinetic energy
#: the relaxation factor removed [J])
STEP_HOOKS = ("step", "after_density", "after_forces", "kick")
#: the per-grain body-force hook of the force loop (:data:`body_terms`): ``term(a, i,
#: params, slot, dim)`` adds its acceleration to ``a[i, :dim]``; ``slot``: the params[]
#: slot of the effect's first parameter
BODY_HOOK = "body"
BODY_ARITY = 5
#: the per-grain hook of the force loop: after grain i's force pass (forces.grain_forces)
#: and before its body forces, a share of a_i (the wall correction's). Inside the
#: parallel loop: plain arrays only (numba 5872/7135), no structure
SHARE_HOOK = "force_share"

#: the per-pair hook of the force pass (forces.grain_forces, composed by engine/hooks.py):
#: for every listed pair (i, s) within H, a term returns its three components of grain
#: i's acceleration [m/s^2]; grain_forces sums them apart, stores the sums in the share
#: its effect books (the first Booking with a share) and adds them to a_i
PAIR_HOOK = "pair"
#: the pair's shared quantities a pair term may use (grain_forces' locals), units SI
PAIR_QUANTITIES = {
    "i": "the grain (row of x, v, rho, p)", "s": "the neighbour's entry: >= 0 a grain in cell order (row of xs, vs, "
    "rs, ps), < 0 the boundary particle -1 - s (row of bx, bv, brho, bp, bsrc, bwall)",
    "grain": "the neighbour is a grain (not a boundary particle)",
    "e0": "x_i - x_j, component 0: the unit pair direction, or (wide kernels without friction, PAIR_F) x_ij itself "
          "with g_ carrying 1/r", "e1": "component 1", "e2": "component 2",
    "g_": "-m dW/dr [kg/m^(D+1)], or -m (dW/dr)/r with PAIR_F", "gf": "g_ (P_i + P_j) / (rho_i rho_j): the "
    "pressure force's factor of e [m/s^2]",
    "vdx": "u_ij . x_ij [m^2/s] (0 unless a term that is on uses vdx or inv_den)",
    "inv_den": "1 / (rho_bar_ij (r^2 + eps h^2)) [m^3/(kg m^2)] (as vdx)",
    "vi0": "u_i [m/s] (0 unless a term uses a velocity)", "vi1": "", "vi2": "",
    "vj0": "u_j [m/s]: a grain's; a boundary particle's (mirrored) only where vdx is computed, else 0 (its wall's "
           "own velocity: friction.boundary_rigid_velocity)", "vj1": "", "vj2": "",
    "rhoi": "rho_i [kg/m^3]", "rhoj": "rho_j", "pi_": "P_i [Pa]", "pj": "P_j", "r2": "|x_ij|^2 [m^2]",
}
#: grain_forces' arrays a pair term may read (its arguments: x, v, rho, p, ids by grain;
#: xs, vs, rs, irs, ps in cell order; the boundary particles' bx, bv, brho, bp, bsrc,
#: bwall; walls, order, dom_lo, dom_hi)
PAIR_ARRAYS = ("x v rho p ids xs vs rs irs ps bx bv brho bp bsrc bwall walls order dom_lo dom_hi").split()
#: the one name a pair term may use only in constant sub-expressions (``params[P[0]] *
#: params[P[2]]``): those are evaluated once per call of the time loop, before any
#: loop (hooks.pair_constants), and the pair loop reads the values
PAIR_CONSTANT_NAMES = frozenset({"params"})

#: the time loop's names a per-step term's arguments may use (stepper.advance's locals;
#: tests/test_effects_hooks.py checks that advance defines each): units SI
_SCALARS = {
    "STRUCT": "forces.grain_forces' structural tuple (DIM, VERT, KERNEL, DERIV, BOUNDARY, VEL, VDX, FRICTION, PAIR_F)",
    "consts": "forces.grain_forces' numeric tuple (m, eps h^2, mu h c, 1/h, 1/h^(D+1), d/h, tiny^2)",
    "DIM": "dimension", "VERT": "the vertical axis (DIM - 1)", "CONT": "density by continuity",
    "BOTTOM_ON": "the bottom row is on", "CSTRUCT": "the contact pass's structure (contact.contact_structure)",
    "n": "grains", "n_b": "boundary particles in use (bottom row, then ghosts)",
    "t": "the time at the end of the step [s]", "dt": "the step [s] (0 at the initial force pass)",
    "fac": "the kick's relaxation factor (1 where relaxation is off)",
    "h": "smoothing length [m]", "H": "support radius [m]", "H2": "the density pass's support radius^2 [m^2]",
    "m": "particle mass [kg]", "rho0": "nominal density [kg/m^3]", "c2": "c_s^2 [m^2/s^2]", "gamma": "EOS exponent",
    "inv_hd": "1/h^D", "d": "grain diameter [m]", "skin": "the neighbour list's skin [m]",
}
_ARRAYS = ("x v a ids rho p cont_t a_diss a_fric a_bnd bx bv brho bp bsrc bwall n_fixed b_origin b_count bin_acc "
           "origin inv_cell shape strides offsets cell_of cell_start order bcell_of bcell_start border "
           "xs vs rs irs ps pos_of flag tmp_sca tmp_id tmp_f tmp_i nbr nbr_n near near_n nbr_f nbr_w x_ref wall_ref "
           "lstate walls params dom_lo dom_hi clock acc status books").split()  # fmt: skip
_STRUCTS = ("grains", "bnd", "cells", "work", "ctl", "cont")
#: hook -> the names its terms' arguments may use: the fields of the named structures
#: (engine/structures.py) by their names, the structures themselves (not at the per-grain
#: hook), the scalars above; and at every hook P, A, B: the literal tuples of the
#: params[] slots of the effect's parameters then of its ``reads``, of the acc[] slots of
#: its bookings, and per booking the place of its share in ``books`` (-1: none)
HOOK_NAMES = {
    **{h: frozenset(_SCALARS) | frozenset(_ARRAYS) | frozenset(_STRUCTS) for h in STEP_HOOKS},
    SHARE_HOOK: frozenset(_SCALARS) - {"t", "dt", "fac"} | {"i", "pa0", "pa1", "pa2"} | frozenset(_ARRAYS),
    PAIR_HOOK: frozenset(PAIR_QUANTITIES) | frozenset(PAIR_ARRAYS) | PAIR_CONSTANT_NAMES,
}
#: names a term's arguments may call besides (builtins)
HOOK_BUILTINS = frozenset({"int", "float", "abs", "min", "max"})
SLOT_ARGS = ("P", "A", "B")


def resolve_term(term):
    """The numba function a term names (itself, ``"module:name"`` imported, a Call's)."""
    term = term.fn if isinstance(term, Call) else term
    if isinstance(term, str):
        mod, _, name = term.partition(":")
        return getattr(importlib.import_module(mod), name)
    return term


def term_name(term) -> str:
    """The function name of a term (a numba function, ``"module:name"`` or a Call)."""
    term = term.fn if isinstance(term, Call) else term
    return term.partition(":")[2] if isinstance(term, str) else term.py_func.__name__


def term_args(call) -> str:
    """The argument list a Call passes (its own, or its function's parameter names)."""
    if call.args:
        return call.args
    return ", ".join(inspect.signature(resolve_term(call.fn).py_func).parameters)


def hook_terms(e, hook) -> tuple:
    """The terms effect ``e`` declares at ``hook``, in calling order: a tuple of Calls
    or numba functions (one, unless the effect gives a tuple); () where it has none."""
    term = e.terms.get(hook)
    if term is None:
        return ()
    return tuple(term) if isinstance(term, tuple) else (term,)


def constant_parts(tree, start=0):
    """(tree, parts): the maximal sub-expressions of an argument list's AST that use
    ``params`` and otherwise only constants and builtins (:data:`PAIR_CONSTANT_NAMES`;
    P, A, B already replaced by their literals), each replaced by ``pair_c[k]`` (k from
    ``start``); parts:
    their ASTs, in order. ValueError where ``params`` is left in a sub-expression that
    also uses a pair quantity (it would be read per pair)."""
    parts = []

    def constant(node):
        names = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
        calls = {n.func.id for n in ast.walk(node) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        allowed = PAIR_CONSTANT_NAMES | HOOK_BUILTINS | set(SLOT_ARGS)
        return bool(names & PAIR_CONSTANT_NAMES) and names <= allowed and calls <= HOOK_BUILTINS

    class Hoist(ast.NodeTransformer):
        def generic_visit(self, node):
            if isinstance(node, ast.expr) and not isinstance(node, ast.Name) and constant(node):
                parts.append(node)
                return ast.copy_location(ast.Subscript(ast.Name("pair_c", ast.Load()), ast.Constant(start + len(parts) - 1),
                                                       ast.Load()), node)  # fmt: skip
            return super().generic_visit(node)

    call = tree.body if isinstance(tree, ast.Expression) else tree
    call.args = [Hoist().visit(a) for a in call.args]
    left = {n.id for a in call.args for n in ast.walk(a) if isinstance(n, ast.Name)} & PAIR_CONSTANT_NAMES
    if left:
        raise ValueError(f"uses {', '.join(sorted(left))} beside a pair quantity (only in constant sub-expressions: "
                         "registry.PAIR_CONSTANT_NAMES)")  # fmt: skip
    return tree, parts


def check_term(e, hook, fn) -> None:
    """Raise ValueError unless ``fn`` (a term, or the function of a Call) is a numba
    function; at a composed hook, unless its arguments use only names the hook has
    (:data:`HOOK_NAMES`, P, A, B, :data:`HOOK_BUILTINS`) and P, A, B only as whole
    tuples or indexed by a constant; at hook "body", unless it takes the hook's five
    arguments; at hook "pair", also unless ``params`` appears only in constant
    sub-expressions (:func:`constant_parts`). (The other hooks' terms are called by the
    passes that name them.)"""
    call = fn if isinstance(fn, Call) else Call(fn)
    if isinstance(call.fn, str):
        return  # resolved when the hooks are composed (engine/hooks.py checks it then)
    if not hasattr(call.fn, "py_func"):
        raise ValueError(f"effect {e.name!r}: term {hook!r} is not a numba function")
    if hook == BODY_HOOK:
        got = len(inspect.signature(call.fn.py_func).parameters)
        if got != BODY_ARITY:
            raise ValueError(f"effect {e.name!r}: term 'body' takes {got} arguments, the hook passes "
                             f"{BODY_ARITY} (a, i, params, slot, dim)")  # fmt: skip
    names = HOOK_NAMES.get(hook)
    if names is None:
        return
    args = term_args(call)
    try:
        tree = ast.parse(f"f({args})", mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"effect {e.name!r}: term {hook!r}: arguments {args!r} do not parse ({exc.msg})") from None
    used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} - {"f"}
    bad = sorted(used - names - HOOK_BUILTINS - set(SLOT_ARGS))
    if bad:
        raise ValueError(f"effect {e.name!r}: term {hook!r} ({call.fn.py_func.__name__}) takes {', '.join(bad)}, "
                         f"which hook {hook!r} does not pass (registry.HOOK_NAMES)")  # fmt: skip
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in SLOT_ARGS:
            if not isinstance(node.slice, ast.Constant):
                raise ValueError(f"effect {e.name!r}: term {hook!r}: {node.value.id} indexed by a non-constant")
    if hook == PAIR_HOOK:
        try:
            constant_parts(tree)
        except ValueError as exc:
            raise ValueError(f"effect {e.name!r}: term {hook!r} ({call.fn.py_func.__name__}) {exc}") from None


#: every attribute an effect must declare (tests/test_effects.py)
REQUIRED = ("name", "description", "needs", "fields", "params", "terms", "reference", "booking", "spec_flag",
            "configure", "describe")  # fmt: skip


class PipelineError(ValueError):
    """An effect is unknown or misses a dependency."""


def check_effect(e) -> None:
    """Raise ValueError naming the attribute an effect lacks or declares wrongly."""
    for attr in REQUIRED:
        if not hasattr(e, attr):
            raise ValueError(f"effect {getattr(e, 'name', e)!r}: no {attr!r}")
    if not e.name or not e.description or not e.reference or not e.spec_flag:
        raise ValueError(f"effect {e.name!r}: name, description, reference and spec_flag must not be empty")
    if not isinstance(e.terms, dict) or not e.terms:
        raise ValueError(f"effect {e.name!r}: terms must name at least one compiled function")
    for hook in e.terms:
        for fn in hook_terms(e, hook):
            ref = fn.fn if isinstance(fn, Call) else fn
            if isinstance(ref, str):  # resolved when the hooks are composed (check_term then)
                if ref.count(":") != 1 or not all(ref.partition(":")[::2]):
                    raise ValueError(f"effect {e.name!r}: term {hook!r} = {ref!r} is not 'module:name'")
            check_term(e, hook, fn)
            if isinstance(fn, Call) and fn.when is not None and not callable(fn.when):
                raise ValueError(f"effect {e.name!r}: term {hook!r}'s 'when' must be a predicate of the spec")
    for hook, pred in getattr(e, "term_when", {}).items():
        if hook not in e.terms or not callable(pred):
            raise ValueError(f"effect {e.name!r}: term_when[{hook!r}] must be a predicate of one of its terms")
    for p in e.params:
        if not isinstance(p, Param) or not p.units or not p.doc:
            raise ValueError(f"effect {e.name!r}: parameter {p!r} needs units and a docstring")
    for f in e.fields:
        if not isinstance(f, Field) or not f.shape or f.shape[0] != "n" or not f.doc:
            raise ValueError(f"effect {e.name!r}: field {f!r} needs a shape (n, ...) and a docstring")
    for b in e.booking:
        if not isinstance(b, Booking) or not b.key:
            raise ValueError(f"effect {e.name!r}: booking {b!r} needs a key")
        if b.share and b.share not in {f.name for f in e.fields}:
            raise ValueError(f"effect {e.name!r}: booking {b.key!r} books field {b.share!r}, which it does not declare")
    if not callable(e.configure) or not callable(e.describe):
        raise ValueError(f"effect {e.name!r}: configure and describe must be callables")


EFFECTS: dict[str, Effect] = {}
for _m in _MODULES:
    check_effect(_m.EFFECT)
    EFFECTS[_m.EFFECT.name] = _m.EFFECT
ORDER = tuple(EFFECTS)

# --- the params[] layout -------------------------------------------------------------
#: parameters of the time loop itself (all SI units)
CORE_PARAMS = (
    Param("H", "m", "smoothing length h"),
    Param("SUPPORT", "m", "support radius H = R h"),
    Param("MASS", "kg", "particle mass m (2D: kg per metre of thickness)"),
    Param("RHO0", "kg/m^3", "nominal density rho0"),
    Param("C", "m/s", "elastic wave speed c_s (CFL step, EOS 5)"),
    Param("CU", "-", "Courant number C_u"),
    Param("D", "m", "grain diameter d"),
    Param("RHO_MAX", "kg/m^3", "divergence bound on density"),
    Param("FROZEN_DENSITY", "-", "1: keep rho and p as given (tests, calibration); 0: density summation"),
)


def _slots():
    out, k, seen = {}, 0, set()
    for owner, params in [("core", CORE_PARAMS)] + [(e.name, e.params) for e in EFFECTS.values()]:
        for p in params:
            if p.name in seen:
                raise ValueError(f"effect {owner!r}: parameter {p.name!r} is declared twice")
            seen.add(p.name)
            out[p.name] = k
            k += p.width
    return out, k


#: slot of each parameter in params[] (stepper.P_<NAME>)
PARAM_SLOTS, N_PARAMS = _slots()
for _e in EFFECTS.values():
    for _r in _e.reads:
        if _r not in PARAM_SLOTS:
            raise ValueError(f"effect {_e.name!r}: reads parameter {_r!r}, which no effect declares")

# --- the acc[] layout (energy bookings, J) ---------------------------------------------
BOOKINGS: dict[str, Booking] = {}
for _e in EFFECTS.values():
    for _b in _e.booking:
        BOOKINGS.setdefault(_b.key, _b)
#: slot of each booking in acc[]
ACC_SLOTS = {k: i for i, k in enumerate(BOOKINGS)}
N_ACC = len(ACC_SLOTS)


def term_slots(e) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(P, A) of a hook term of effect ``e``: the params[] slots of its parameters then
    of its ``reads``, the acc[] slots of its bookings."""
    return (tuple(PARAM_SLOTS[p.name] for p in e.params) + tuple(PARAM_SLOTS[r] for r in e.reads),
            tuple(ACC_SLOTS[b.key] for b in e.booking))  # fmt: skip


def resolve_pipeline(names) -> tuple[str, ...]:
    """Check the effect names and their needs; return them in engine order."""
    names = list(names)
    seen = set()
    for n in names:
        if n not in EFFECTS:
            known = ", ".join(sorted(EFFECTS))
            raise PipelineError(f"effects: unknown effect {n!r} (known effects: {known})")
        if n in seen:
            raise PipelineError(f"effects: effect {n!r} is named twice")
        seen.add(n)
    for n in names:
        for need in EFFECTS[n].needs:
            if need not in seen:
                raise PipelineError(f"effects: effect {n!r} needs effect {need!r}, which the scene does not name")
        for other in EFFECTS[n].extra.get("excludes", ()):
            if other in seen:
                raise PipelineError(f"effects: effect {n!r} replaces effect {other!r}: name one of them, not both")
    return tuple(e for e in ORDER if e in seen)


def spec_flags(pipeline) -> dict[str, bool]:
    """The StepperSpec switch of every registered effect: on for the named ones."""
    return {e.spec_flag: e.name in pipeline for e in EFFECTS.values()}


def fields_for(pipeline) -> set[str]:
    """The names of the per-grain fields the pipeline allocates."""
    return {f.name for n in pipeline for f in EFFECTS[n].fields}


def all_fields() -> dict[str, Field]:
    """Every field any effect declares, by name (the first declaration)."""
    out: dict[str, Field] = {}
    for e in EFFECTS.values():
        for f in e.fields:
            out.setdefault(f.name, f)
    return out


def bookings_for(pipeline) -> tuple[Booking, ...]:
    """The energy bookings of the named effects (each key once)."""
    out: dict[str, Booking] = {}
    for n in pipeline:
        for b in EFFECTS[n].booking:
            out.setdefault(b.key, b)
    return tuple(out.values())


def markdown_table() -> str:
    """docs/effects.md: the registry as a table (generated; tests check it is current)."""
    lines = [
        "# Effects",
        "",
        "Generated from the registry (`sph_service/engine/effects/`) by",
        "`python -m sph_service.engine.effects --markdown`; tests/test_effects.py fails when it is stale.",
        "A scene names its effects (`effects = [...]`); only those are compiled and allocated.",
        "Terms at the hooks step, after_density, after_forces, kick and force_share are written into the",
        "time loop as calls (engine/hooks.py); pair terms into the force pass's pair loop",
        "(forces.grain_forces, the same way); body terms are composed into one inlined function.",
        "How to add an effect: the docstring of",
        "`sph_service/engine/effects/__init__.py`.",
        "",
        "| effect | what | needs | fields | parameters | energy booking | terms | reference |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in EFFECTS.values():
        fields = ", ".join(f"`{f.name}` ({', '.join(map(str, f.shape))})" for f in e.fields) or "-"
        params = ", ".join(f"`{p.name.lower()}` [{p.units}]" for p in e.params) or "-"
        books = ", ".join(f"`{b.key}`" for b in e.booking) or "-"
        terms = ", ".join(f"{h}: " + " + ".join(f"`{term_name(fn)}`" for fn in hook_terms(e, h)) for h in e.terms)
        lines.append(
            f"| `{e.name}` | {e.description} | {', '.join(e.needs) or '-'} | {fields} | {params} | {books} | "
            f"{terms} | {e.reference}; {e.source} |"
        )
    lines += ["", "Core parameters of the time loop (params[] slots before the effects'):", ""]
    lines += [f"- `{p.name.lower()}` [{p.units}]: {p.doc}" for p in CORE_PARAMS]
    lines += ["", "Parameters of the effects:", ""]
    for e in EFFECTS.values():
        for p in e.params:
            src = f" ({p.source})" if p.source else ""
            lines.append(f"- `{e.name}.{p.name.lower()}` [{p.units}]: {p.doc}{src}")
    return "\n".join(lines) + "\n"


# --- hook "body": per-grain body forces, composed at import --------------------------
#: (BODY_HOOK, above: the hook whose terms the stepper calls through :data:`body_terms`)


def compose_body_terms(effects):
    """(njit function ``body(on, a, i, params, dim)``, names): every ``"body"`` term of
    ``effects`` (in their order), each called when its entry of the tuple ``on`` is
    true. Generated source: the terms are globals of the composed function, not
    closure cells (numba's cache key hashes closure contents, and a dispatcher's hash
    differs from one process to the next; the stepper closes over ``on`` only, a tuple
    of bools). Inlined into its caller, where ``on`` is a compile-time constant: a term
    that is off leaves no code."""
    glob, lines, names = {}, ["def body(on, a, i, params, dim):"], []
    for e in effects:
        fn = e.terms.get(BODY_HOOK)
        if fn is None:
            continue
        k = len(names)
        slot = PARAM_SLOTS[e.params[0].name] if e.params else -1
        glob[f"term_{k}"] = fn
        lines += [f"    if on[{k}]:  # {e.name}", f"        term_{k}(a, i, params, {slot}, dim)"]
        names.append(e.name)
    lines.append("    return None")
    exec(compile("\n".join(lines) + "\n", f"<effects hook {BODY_HOOK!r}>", "exec"), glob)
    return njit(inline="always")(glob["body"]), tuple(names)


#: the composed hook and the effects it calls, in registry order
body_terms, BODY_EFFECTS = compose_body_terms(EFFECTS.values())


def body_switches(spec) -> tuple[bool, ...]:
    """The ``on`` tuple for :data:`body_terms`: each body effect's StepperSpec switch."""
    return tuple(bool(getattr(spec, EFFECTS[n].spec_flag)) for n in BODY_EFFECTS)
