"""The serial twin's density pass keeps numba's reference counting out of its pair loop.

numba's IR-level inlining (``inline="always"``) of a helper that takes an array copies
that array into a variable of the caller's loop body; when the copy sits in a branch
(pairs.pair_sums: a grain's neighbour is a grain, read from ``xs``, or a boundary
particle, read from ``bx``) numba's reference-count pruning leaves an atomic
NRT_incref / NRT_decref pair around every pair evaluation. In the parallel
compilation the loop body is outlined and has none, which made the serial twin's
density pass ~25 % slower than the parallel compilation on one thread (engine/neighbours.py,
dist2). Checked on the optimised LLVM IR of a fresh (uncached) compilation of the
serial twin, with the numba-inlined helper as the control that shows the check can fail.
"""

import re

import numpy as np
from numba import njit

from sph_service.engine import stepper  # noqa: F401  (first: the engine's own import order)
from sph_service.engine import neighbours, pairs
from sph_service.engine.kernels import COMPOSITE, DERIV_COMPOSITE
from sph_service.engine.twins import SERIAL_FLAGS, renamed_serial


#: the density pass's structure (KERNEL, DERIV, DIM, PAIR_F, CONT) of the paper's scenes
S = (COMPOSITE, DERIV_COMPOSITE, 2, False, False)


def inputs():
    """A tiny density pass: 3 grains in 2D, 2 boundary particles, grain and boundary
    entries mixed in the rows (the branch in the pair loop taken both ways)."""
    xs = np.array([[0.0, 0.0], [0.5, 0.1], [1.0, 0.0]])
    bx = np.array([[0.2, -0.5], [0.8, -0.5]])
    nbr = np.array([[1, -1, 0, 0], [0, 2, -2, 0], [1, -2, 0, 0]], dtype=np.int32)
    nbr_n = np.array([2, 3, 2], dtype=np.int32)
    near = np.zeros_like(nbr)
    near_n = np.zeros_like(nbr_n)
    empty = np.zeros((0, 0))
    h = 1.0
    consts = (h * h, 1.0 / h, 1.0 / h**2, 1.0, 1.0, h, h * h)
    out = [np.zeros(3) for _ in range(5)]  # rho, p, rs, irs, ps
    cont = (False, 1.0, np.zeros(3), np.ones(3), np.ones(2))  # advance, scale, cont_t, inv_old, brho (no continuity)
    return (3, np.arange(3), xs, bx, nbr, nbr_n, near, near_n, empty, empty, True, 1.0, consts, 1.0, 1.0, 1.0, 1.0,
            1.0, *cont, *out)  # fmt: skip


def driver(twin):
    """A fresh (uncached: numba shows no IR of cached code) compilation that calls
    ``twin`` as the serial stepper does: the structure a closure constant (literal)."""
    def run(n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, s_w0, C, m, inv_hd, rho0, c2, gamma,
            advance, scale, cont_t, inv_old, brho, rho, p, rs, irs, ps):  # fmt: skip
        twin(S, n, order, xs, bx, nbr, nbr_n, near, near_n, nbr_f, nbr_w, summed, s_w0, C, m, inv_hd, rho0, c2, gamma,
             advance, scale, cont_t, inv_old, brho, rho, p, rs, irs, ps)  # fmt: skip

    return njit(**SERIAL_FLAGS)(run)


def refcounts_in_loops(dispatcher) -> int:
    """NRT_incref/NRT_decref calls in basic blocks on a cycle of the control-flow graph
    (inside a loop) of every compiled function of the optimised LLVM module, Python
    wrappers left out."""
    ir = dispatcher.inspect_llvm(dispatcher.signatures[0])
    total = 0
    for chunk in re.split(r"\n(?=define )", ir):
        head = chunk.split("\n", 1)[0]
        if not head.startswith("define") or "@_ZN7cpython" in head or "@cfunc." in head:
            continue
        body, label = {}, "entry"
        for line in chunk.split("\n")[1:]:
            m = re.match(r'^"?([\w.$-]+)"?:', line)
            if m:
                label = m.group(1)
            body.setdefault(label, []).append(line)
        succ = {b: re.findall(r'label %"?([\w.$-]+)"?', " ".join(ls)) for b, ls in body.items()}
        for b, ls in body.items():
            if on_cycle(b, succ):
                total += sum(len(re.findall(r"call void @NRT_(?:incref|decref)\(", ln)) for ln in ls)
    return total


def on_cycle(start, succ) -> bool:
    """Whether block ``start`` can reach itself."""
    seen, todo = set(), list(succ.get(start, ()))
    while todo:
        b = todo.pop()
        if b == start:
            return True
        if b not in seen:
            seen.add(b)
            todo.extend(succ.get(b, ()))
    return False


def test_serial_density_pass_has_no_reference_counting_in_its_loops():
    args = inputs()
    fresh = driver(njit(**SERIAL_FLAGS)(renamed_serial(pairs.pair_sums.py_func)))
    fresh(*args)
    assert refcounts_in_loops(fresh) == 0
    # the same results as the production twin (the check looks at the right code)
    got = [a.copy() for a in args[-5:]]
    for a in args[-5:]:
        a[:] = 0.0
    pairs.pair_sums_serial(S, *args)
    for a, b in zip(got, args[-5:]):
        np.testing.assert_array_equal(a, b)
    assert np.all(got[0] > 0.0)


def test_control_numba_inlined_distance_counts_references_per_pair():
    """The control: dist2 inlined by numba (inline="always", as before) puts the
    reference counting back into the pair loop -- the check above can fail."""
    args = inputs()
    inlined = njit(inline="always")(neighbours.dist2.py_func)
    control = driver(njit(**SERIAL_FLAGS)(renamed_serial(pairs.pair_sums.py_func, {"dist2": inlined})))
    control(*args)
    assert refcounts_in_loops(control) > 0
