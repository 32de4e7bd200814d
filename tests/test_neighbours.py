"""Cell lists against brute force, with grains on cell edges and pairs at exactly r = H."""

import numpy as np
import pytest

from sph_service.engine.neighbours import Grid, build_cell_list, pairs_brute_force, pairs_cell_list


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("reach", [1, 2])
def test_random_matches_brute_force(dim, seed, reach):
    """Cells of H (3^D stencil) and of H/2 (5^D stencil, the engine's for wide kernels)."""
    rng = np.random.default_rng(seed)
    n = {1: 200, 2: 600, 3: 500}[dim]
    H = 0.1
    x = rng.uniform(0.0, 1.0, (n, dim))
    # a quarter of the grains exactly on cell edges (multiples of H / reach) and on the box faces
    x[: n // 4] = np.round(x[: n // 4] / (H / reach)) * (H / reach)
    got = pairs_cell_list(x, H, np.zeros(dim), np.ones(dim), reach)
    ref = pairs_brute_force(x, H)
    assert got.shape[0] > n  # the test has real pairs in it
    np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("reach", [1, 2])
def test_pairs_at_exactly_support_radius(reach):
    H = 0.25
    x = np.array([[0.0, 0.0], [0.25, 0.0], [0.5, 0.0], [0.0, 0.25], [0.75, 0.75], [0.125, 0.5], [0.375, 0.5]])
    got = pairs_cell_list(x, H, [0, 0], [1, 1], reach)
    ref = pairs_brute_force(x, H)
    np.testing.assert_array_equal(got, ref)
    assert [0, 1] in got.tolist() and [1, 2] in got.tolist() and [0, 3] in got.tolist()
    assert [5, 6] in got.tolist()  # r = H between two H/2 cell edges, two cells apart


@pytest.mark.parametrize("reach", [1, 2])
def test_particles_on_the_box_faces_and_corners(reach):
    """The box's faces and corners are inner cells of the padded grid: pairs across
    them (and a particle exactly on ``hi``) are found with either stencil."""
    H = 0.2
    g = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    x = np.array([[a, b] for a in g for b in (0.0, 1.0)] + [[0.0, a] for a in g[1:-1]] + [[1.0, 0.9]])
    got = pairs_cell_list(x, H, [0, 0], [1, 1], reach)
    np.testing.assert_array_equal(got, pairs_brute_force(x, H))


def test_grid_stencil_shape():
    for reach, width in ((1, 3), (2, 5)):
        g = Grid([0, 0, 0], [1, 1, 1], 0.1 / reach, reach)
        assert g.offsets.size == width**3
        # rows of ``width`` consecutive cells along axis 0 (what the stepper walks)
        rows = g.offsets.reshape(-1, width)
        assert np.all(np.diff(rows, axis=1) == 1)
    with pytest.raises(ValueError):
        Grid([0, 0], [1, 1], 0.1, 3)


def test_cell_list_is_a_permutation_in_cell_order():
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (300, 2))
    g = Grid([0, 0], [1, 1], 0.1)
    origin, inv, shape, strides, _ = g.arrays()
    cell_of = np.empty(300, np.int64)
    start = np.empty(g.n_cells + 1, np.int64)
    order = np.empty(300, np.int64)
    build_cell_list(x, 300, origin, inv, shape, strides, cell_of, start, order)
    assert sorted(order) == list(range(300))
    assert np.all(np.diff(cell_of[order]) >= 0)
    for c in range(g.n_cells):
        assert np.all(cell_of[order[start[c] : start[c + 1]]] == c)
