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


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("reach", [1, 2])
def test_grains_above_the_grids_top_share_its_top_row_and_keep_their_pairs(dim, reach):
    """The engine's grid reaches only geometry.grid_top (a tall open domain costs no
    cells): grains above it are binned into the top row (cell_index clamps). Every pair
    within H is still found, exactly as by brute force, with most grains far above the
    grid (heights up to 30 x its top) and a cluster straddling its top edge."""
    rng = np.random.default_rng(3)
    n, H = 500, 0.1
    x = rng.uniform(0.0, 1.0, (n, dim))
    x[: n // 2, -1] = rng.uniform(1.0, 30.0, n // 2)  # far above the grid
    x[n // 2 : n // 2 + 100, -1] = rng.uniform(0.7, 1.3, 100)  # across its top edge
    x[n // 2 + 100 : n // 2 + 200] = x[n // 2 + 100 : n // 2 + 200] * 0.05 + np.array([0.5] * (dim - 1) + [20.0])  # a dense cluster up high
    hi = np.ones(dim)
    got = pairs_cell_list(x, H, np.zeros(dim), hi, reach)
    ref = pairs_brute_force(x, H)
    assert (x[:, -1] > 1.0).sum() > n // 2 and got.shape[0] > n
    np.testing.assert_array_equal(got, ref)


def test_a_tall_open_top_costs_no_cells_and_changes_no_bit():
    """paper_collapse with a 200 m open top (the domain rule's energy bound is of that
    order at lab scale) gets the grid of its 1 m top (geometry.grid_top: 0.48 m, three
    column heights), the same cell count in the cost estimate, and the same collapse bit
    for bit (no grain rises above the grid in these steps)."""
    from sph_service.assembly.cost import estimate_cost
    from tests._scenes import scene, sim_of

    low, tall = sim_of("paper_collapse"), sim_of("paper_collapse", geometry__domain_height=200.0)
    assert tall.dom_hi[-1] == 200.0 and tall.grid.n_cells == low.grid.n_cells
    assert estimate_cost(scene("paper_collapse", geometry__domain_height=200.0)).grid_cells == tall.grid.n_cells
    for sim in (low, tall):
        sim.initialise()
        sim.advance_to(0.25)  # the gate opens at 0.2 s
    assert np.array_equal(low.x, tall.x) and np.array_equal(low.v, tall.v)
