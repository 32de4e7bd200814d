"""The hooks of the time loop, composed from the effects registry as generated source.

Each effect declares its terms under ``terms={hook: ...}``; for the per-step hooks
(registry.STEP_HOOKS: "step", "after_density", "after_forces", "kick") and the per-grain
share of the force loop (registry.SHARE_HOOK, "force_share") a term is a
:class:`~.effects.base.Call`: a numba function and its argument list, written over the
names of the time loop (registry.HOOK_NAMES: ``walls``, ``dt``, ``near``, ``acc``, the
literal slot tuples ``P``, ``A``, ``B``, ...; a bare function: its parameter names).

:func:`compose` writes the time loop for one scene: the source of stepper.advance,
with each hook's marker statement (``after_forces_terms(t=t, fac=1.0)``: a call of the
hook's name, keyword arguments giving this site's value of a name) replaced by the
calls of the terms that are on, each with its arguments as written (P, A, B replaced by
their literals: ``walls_power(S, C, acc, 1, 2, dt, n, x, ...)``), nothing for a term
that is off. So a pass is called from the time loop with the loop's own arrays, exactly
as a hand-written call: no argument copies, no reference-count traffic. (Composed njit
functions inlined at the hooks cost one atomic reference-count increment and decrement
per array they pass on and per call -- ~0.5 us per step at the 8-grain column, straight
line; ~2 us with run-time switches, which also defeat numba's reference-count pruning;
effects/__init__.py, "How the stepper composes them".)

Hook "pair" (registry.PAIR_HOOK) is composed the same way into the force pass's pair
loop: :func:`pair_forces` writes forces.grain_forces for a scene (its three markers:
the terms' sums, their calls per pair, the total a_i and the tuple of the sums it
returns), and the time loop calls that function; the constant parts of the terms'
arguments (over ``params``) are computed by the time loop once per call, at its
``pair_c = pair_consts_terms()`` marker (:func:`pair_constants_source`), and the sums
stored into their shares at its ``pair_store_terms()`` marker.

The generated function keeps the original's file name and line numbers (a term's calls
share its marker's first line; the marker's other lines are left blank), its closure
(the same constants) and its globals plus the terms (``_hook_<hook>_<k>``; the serial
twin's bound to the terms' serial twins, twins.serial_twin). Numba's on-disk cache keys
it by its bytecode and closure: a different composition is a different entry; the
stepper also closes over :data:`STAMP` (the source files of terms outside the engine).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import inspect
import os
import textwrap

from . import forces
from .effects.base import Call
from .effects.registry import BODY_EFFECTS, BODY_HOOK, EFFECTS, PAIR_HOOK, SHARE_HOOK, STEP_HOOKS, check_term
from .effects.registry import constant_parts, hook_terms, resolve_term, term_args, term_slots
from .jit import IN_ORDER_FASTMATH, PAIR_FASTMATH, njit
from .layout import booked_shares, stores_pair_gradients
from .twins import serial_twin

#: every hook composed into the time loop
COMPOSED = STEP_HOOKS + (SHARE_HOOK,)
#: the time loop's markers of hook "pair": the terms' constants (``pair_c =
#: pair_consts_terms()``), their sums where the force pass is off (``pq =
#: pair_zero_terms()``) and the stores of their sums into their booked shares
#: (``pair_store_terms()``)
PAIR_CONSTS = "pair_consts"
LOOP_PAIR_MARKERS = (PAIR_CONSTS, "pair_zero", "pair_store")
#: the markers of forces.grain_forces (hook "pair": :func:`pair_forces`)
PAIR_MARKERS = ("pair_begin", PAIR_HOOK, "pair_end")


def _groups(hook, effects):
    """[(Call, [effects])]: each distinct term of the hook once (a term shared by several
    effects -- the contact pass -- with all of them), in registry order."""
    out = []
    for e in effects:
        for term in hook_terms(e, hook):
            call = term if isinstance(term, Call) else Call(term)
            fn = resolve_term(call.fn)
            check_term(e, hook, Call(fn, call.args))
            for g in out:
                if resolve_term(g[0].fn) is fn and g[0].args == call.args:
                    g[1].append(e)
                    break
            else:
                out.append((call, [e]))
    return out


#: hook -> [(Call, [effects declaring it])]
GROUPS = {h: _groups(h, EFFECTS.values()) for h in COMPOSED + (PAIR_HOOK,)}
#: hook -> the effect names of each of its terms
HOOKS = {h: tuple(tuple(e.name for e in es) for _, es in g) for h, g in GROUPS.items()}


def hook_switches(hook, spec):
    """(on, bk) for ``hook``: per term, whether it runs (any of its effects is on and,
    where the effect gives one, its ``term_when`` holds), and B, per booking of its
    (first) effect, the place of the booked share in the stepper's ``books``
    (layout.booked_shares; -1: no share, or not booked)."""
    shares = [f for f, _ in booked_shares(spec)]
    on, bk = [], []
    for (call, _), names in zip(GROUPS[hook], HOOKS[hook]):
        runs = False
        for n in names:
            e = EFFECTS[n]
            when = call.when if call.when is not None else e.term_when.get(hook)
            runs = runs or (bool(getattr(spec, e.spec_flag)) and (when is None or bool(when(spec))))
        on.append(runs)
        bk.append(tuple(shares.index(b.share) if b.share in shares else -1 for b in EFFECTS[names[0]].booking))
    return tuple(on), tuple(bk)


class _Subst(ast.NodeTransformer):
    """P, A, B -> their literal tuples (P[k] -> the literal int); a site's names -> its values."""

    def __init__(self, slots, site):
        self.slots, self.site = slots, site

    def visit_Subscript(self, node):
        if isinstance(node.value, ast.Name) and node.value.id in self.slots and isinstance(node.slice, ast.Constant):
            return ast.copy_location(ast.Constant(self.slots[node.value.id][node.slice.value]), node)
        return self.generic_visit(node)

    def visit_Name(self, node):
        if node.id in self.slots:
            return ast.copy_location(ast.Constant(self.slots[node.id]), node)
        if node.id in self.site:
            return ast.copy_location(self.site[node.id], node)
        return node


def term_calls(hook, on, bk, site=None, prefix="") -> list[str]:
    """The statements of ``hook`` for the switches ``on``, ``bk``: per term that is on,
    ``_hook_<hook>_<k>(<its arguments>)`` (``prefix`` before it: ``"removed += "``);
    ``site``: {name: expression source} at this marker."""
    site = {k: ast.parse(v, mode="eval").body for k, v in (site or {}).items()}
    out = []
    for k, (call, es) in enumerate(GROUPS[hook]):
        if not on[k]:
            continue
        P, A = term_slots(es[0])
        tree = ast.parse(f"f({term_args(call)})", mode="eval")
        tree = _Subst({"P": P, "A": A, "B": bk[k]}, site).visit(tree)
        args = ast.unparse(tree)[2:-1]
        out.append(f"{prefix}_hook_{hook}_{k}({args})")
    return out


def term_globals(serial=False) -> dict:
    """The generated time loop's globals beyond the stepper's: every term by its name
    ``_hook_<hook>_<k>`` (``serial``: its serial twin)."""
    out = {}
    for h, groups in GROUPS.items():
        if h == PAIR_HOOK:
            continue  # (the pair terms are globals of the composed grain_forces)
        for k, (call, _) in enumerate(groups):
            fn = resolve_term(call.fn)
            out[f"_hook_{h}_{k}"] = serial_twin(fn) if serial else fn
    return out


def _markers(tree, hooks=COMPOSED):
    """[(first line, last line, hook, site, prefix)] of the marker statements in a
    function's AST: ``<hook>_terms(name=value, ...)`` as a statement, ``x +=
    <hook>_terms(...)`` or ``x, y = <hook>_terms(...)``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr):
            value, prefix = node.value, ""
        elif isinstance(node, ast.AugAssign) and isinstance(node.op, ast.Add) and isinstance(node.target, ast.Name):
            value, prefix = node.value, f"{node.target.id} += "
        elif isinstance(node, ast.Assign) and len(node.targets) == 1:
            value, prefix = node.value, f"{ast.unparse(node.targets[0])} = "
        else:
            continue
        if isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id.endswith("_terms"):
            hook = value.func.id[: -len("_terms")]
            if hook in hooks:
                site = {kw.arg: ast.unparse(kw.value) for kw in value.keywords}
                out.append((node.lineno, node.end_lineno, hook, site, prefix))
    return out


def file_lines(path) -> list[str]:
    """The lines of a source file, read now: a module keeps them from its import on
    (stepper.py), so that a file edited while the process runs (an upgrade, a
    developer) cannot hand :func:`compose` other lines than those compiled."""
    with open(path, encoding="utf-8") as f:
        return f.readlines()


def _factory(func, lines, first, replace, hooks=COMPOSED, extra_free=()):
    """``func`` re-made from its source ``lines`` at their line numbers, each marker of
    ``hooks`` replaced by ``replace(hook, site, prefix)`` (a list of statements), its
    closure the original's constants (a factory function whose parameters are its free
    variables), then ``extra_free`` (names the replacements may use as constants)."""
    src = textwrap.dedent("".join(lines))
    indent = len(lines[0]) - len(lines[0].lstrip())
    body = src.splitlines()
    for lo, hi, hook, site, prefix in _markers(ast.parse(src), hooks):
        calls = replace(hook, site, prefix)
        if calls is None:
            continue
        pad = body[lo - 1][: len(body[lo - 1]) - len(body[lo - 1].lstrip())]
        body[lo - 1] = pad + ("; ".join(calls) if calls else "pass")
        for j in range(lo, hi):
            body[j] = ""
    free = func.__code__.co_freevars + tuple(extra_free)
    head = "\n" * max(first - 2, 0) + f"def _compose_factory({', '.join(free)}):\n"
    return head + textwrap.indent("\n".join(body), " " * max(indent, 4)) + f"\n    return {func.__name__}\n"


def _make(func, text, glob, extra=()):
    exec(compile(text, func.__code__.co_filename, "exec"), glob)
    out = glob["_compose_factory"](*[c.cell_contents for c in (func.__closure__ or ())], *extra)
    out.__qualname__ = func.__qualname__
    out.__module__ = func.__module__
    out.__doc__ = func.__doc__
    return out


def _shape(code):
    """What must agree between a function and its re-made twin (not the bytecode: a
    name bound by an import in the original module compiles to LOAD_ATTR, elsewhere to
    LOAD_METHOD): the lines that have code, the local names, the constants (strings as
    inspect.cleandoc gives them: a module-level function re-made inside the factory has
    its docstring indented once more)."""
    consts = tuple(inspect.cleandoc(c) if isinstance(c, str) else c for c in code.co_consts)
    return {ln for _, _, ln in code.co_lines()}, code.co_varnames, consts, sorted(code.co_names)


def compose(func, spec, serial=False, source=None):
    """``func`` (the stepper's nested time loop, a closure) rewritten for ``spec``: each
    hook marker replaced by its terms' calls (module docstring); same name, file name,
    line numbers, closure and globals, plus :func:`term_globals` (``serial``: the
    terms' serial twins). ``source``: :func:`file_lines` of func's file, taken at import
    (default: read now); checked against ``func``'s code (:func:`_shape`; RuntimeError
    if the file changed since ``func`` was compiled)."""
    lines, first = _checked_source(func, source)

    def replace(hook, site, prefix):
        if hook == PAIR_CONSTS:
            return [prefix + pair_constants_source(spec)]
        terms = pair_parts(spec)[1]
        if hook == "pair_zero":
            return [prefix + "(" + "".join("0.0, " for _ in range(3 * len(terms))) + ")"]
        if hook == "pair_store":
            return [f"store(books[{b}], i, DIM, pq[{3 * j}], pq[{3 * j + 1}], pq[{3 * j + 2}])"
                    for j, (_, _, b) in enumerate(terms) if b >= 0]  # fmt: skip
        return term_calls(hook, *hook_switches(hook, spec), site, prefix)

    text = _factory(func, lines, first, replace, COMPOSED + LOOP_PAIR_MARKERS)
    # the time loop calls the scene's composed force pass (grain_forces, a global)
    return _make(func, text, {**func.__globals__, **term_globals(serial), "grain_forces": pair_forces(spec)[0]})


def _checked_source(func, source=None, hooks=COMPOSED + LOOP_PAIR_MARKERS):
    """(lines, first line) of ``func``'s source (``source``: its file's lines, taken at
    import; default: read now), checked against its compiled code (:func:`_shape`)."""
    first = func.__code__.co_firstlineno
    lines = inspect.getblock((source or file_lines(func.__code__.co_filename))[first - 1:])
    same = _make(func, _factory(func, lines, first, lambda *a: None, hooks), dict(func.__globals__))
    if _shape(same.__code__) != _shape(func.__code__):
        raise RuntimeError(f"{func.__code__.co_filename}: the source of {func.__qualname__} differs from its "
                           "compiled code (the file changed since it was imported): restart the process")
    return lines, first


# --- hook "pair": the force pass's pair loop (forces.grain_forces) ----------------------
#: forces.py's lines at import (the template's source, as stepper._SOURCE)
_FORCES_SOURCE = file_lines(forces.__file__)
#: the pair quantities that need the velocities read, and those that need vdx / inv_den
#: computed (the structural switches VEL and VDX of grain_forces)
_VELOCITY_NAMES = frozenset({"vdx", "inv_den", "vi0", "vi1", "vi2", "vj0", "vj1", "vj2"})
_VDX_NAMES = frozenset({"vdx", "inv_den"})


@functools.lru_cache(maxsize=None)
def pair_parts(spec) -> tuple[tuple[str, ...], tuple[tuple[int, str, int], ...]]:
    """(constants, terms) of hook "pair" for ``spec``: the constant sub-expressions of
    the arguments of the terms that are on (sources over ``params``, P, A, B as literals;
    registry.constant_parts), and per term that is on (k, its argument list with those
    replaced by ``pair_c[j]``, the place in ``books`` of the share its sums are stored
    in, -1: none)."""
    on, bk = hook_switches(PAIR_HOOK, spec)
    consts, terms = [], []
    for k, (call, es) in enumerate(GROUPS[PAIR_HOOK]):
        if not on[k]:
            continue
        P, A = term_slots(es[0])
        tree = _Subst({"P": P, "A": A, "B": bk[k]}, {}).visit(ast.parse(f"f({term_args(call)})", mode="eval"))
        tree, parts = constant_parts(tree, len(consts))
        consts += [ast.unparse(x) for x in parts]
        terms.append((k, ast.unparse(tree)[2:-1], next((b for b in bk[k] if b >= 0), -1)))
    return tuple(consts), tuple(terms)


def pair_structure(spec) -> tuple[bool, bool]:
    """(VEL, VDX) for grain_forces: whether a pair term that is on uses a velocity, and
    whether it uses vdx or inv_den (computed, with the boundary particles' velocities
    read, only then)."""
    used = set()
    for k, args, _ in pair_parts(spec)[1]:
        used |= {n.id for n in ast.walk(ast.parse(f"f({args})", mode="eval")) if isinstance(n, ast.Name)}
    return bool(used & _VELOCITY_NAMES), bool(used & _VDX_NAMES)


def pair_constants_source(spec) -> str:
    """The tuple ``pair_c`` the time loop computes once per call (before any loop) and
    passes to grain_forces: the pair terms' constant parts, then 0.0 (never empty)."""
    return "(" + ", ".join(pair_parts(spec)[0] + ("0.0",)) + ",)"


def pair_constants(spec, params) -> tuple:
    """``pair_c`` computed in Python (benchmarks/_passes.py): the same IEEE operations."""
    return eval(pair_constants_source(spec), {"__builtins__": {}}, {"params": params})  # noqa: S307 (our source)


def _pair_replace(terms):
    """The replacement of grain_forces' markers (forces.py docstring) for ``terms``."""

    def replace(hook, site, prefix):
        if hook == "pair_begin":
            return ["_pair_key = PAIR_KEY"] + [f"_p{k}_{c} = 0.0" for k, _, _ in terms for c in range(3)]
        if hook == PAIR_HOOK:
            out = []
            for k, args, _ in terms:
                out.append(f"_q{k}_0, _q{k}_1, _q{k}_2 = _hook_pair_{k}({args})")
                out += [f"_p{k}_{c} += _q{k}_{c}" for c in range(3)]
            return out
        total = [" + ".join([site[f"a{c}"]] + [f"_p{k}_{c}" for k, _, _ in terms]) for c in range(3)]
        sums = "".join(f"_p{k}_{c}, " for k, _, _ in terms for c in range(3))
        return [prefix + ", ".join(total) + f", ({sums})"]

    return replace


@functools.lru_cache(maxsize=1)
def _forces_template():
    """(lines, first line) of forces.grain_forces, checked once per process."""
    return _checked_source(forces.grain_forces, _FORCES_SOURCE, PAIR_MARKERS)


@functools.lru_cache(maxsize=None)
def pair_forces(spec):
    """(numba function, key): forces.grain_forces written for ``spec`` (its markers
    replaced by the calls of the pair terms that are on, forces.py docstring), compiled
    with numba's cache (same file, name and line numbers; its closure holds ``key``, a
    digest of the composed source, its constants, its fast-math flags (jit.py) and
    :data:`STAMP`, so that each composition is its own cache entry). The stepper closes
    over ``key`` too."""
    func = forces.grain_forces
    lines, first = _forces_template()
    consts, terms = pair_parts(spec)
    text = _factory(func, lines, first, _pair_replace(terms), PAIR_MARKERS, ("PAIR_KEY",))
    # the fast-math flags (jit.py): reassociation where the pass reads stored gradients
    flags = PAIR_FASTMATH if stores_pair_gradients(spec) else IN_ORDER_FASTMATH
    digest = hashlib.sha256("\n".join((text, *consts, STAMP, *sorted(flags))).encode()).hexdigest()
    key = int(digest[:15], 16)
    glob = {**func.__globals__, **{f"_hook_pair_{k}": resolve_term(GROUPS[PAIR_HOOK][k][0].fn) for k, _, _ in terms}}
    return njit(cache=True, error_model="numpy", fastmath=flags)(_make(func, text, glob, (key,))), key


def _stamp() -> str:
    """A digest of the source files of the hooks' terms that lie outside
    sph_service/engine (an effect registered from elsewhere, registry.EXTRA_ENV). The
    stepper closes over it, so that numba's cache key (which hashes closure contents)
    changes with them; engine/numba_cache.py covers the engine's own files."""
    engine = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    fns = [resolve_term(EFFECTS[n].terms[BODY_HOOK]) for n in BODY_EFFECTS]
    fns += [resolve_term(c.fn) for g in GROUPS.values() for c, _ in g]
    for path in sorted({inspect.getsourcefile(fn.py_func) or "" for fn in fns}):
        if path and not os.path.abspath(path).startswith(engine + os.sep):
            with open(path, "rb") as f:
                h.update(f.read())
    return h.hexdigest()


#: see :func:`_stamp`
STAMP = _stamp()
