"""The deposited packing (assembly/packing.py, geometry.packing = "deposited").

Sequential deposition is exact geometry: every grain is placed touching two others at
r = d. The tolerances below are round-off bounds: the smallest centre distance measured
over these cases is 1 - 1.6e-15 d, the bound 1 - 1e-9 leaves room for any platform's
libm and says that no grain overlaps another by more than round-off.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from sph_service.assembly.geometry import build_layout
from sph_service.assembly.packing import check_deposit, deposit, holds
from sph_service.scene import load_scene

D = 0.016  # [m]


def _floor(width):
    fx = (0.5 + np.arange(int(width / D) + 2)) * D
    return fx[fx < width + D]


@pytest.mark.parametrize("per_layer, n, seed", [(10, 120, 1), (10, 120, 2), (40, 1000, 3), (7, 300, 4)])
def test_every_deposited_grain_rests_on_two_and_none_overlaps(per_layer, n, seed):
    width = (per_layer + 0.5) * D
    x = deposit(n, 0.0, width, D, _floor(width), np.random.default_rng(seed))
    c = check_deposit(x, 0.0, width, D, _floor(width))
    assert x.shape == (n, 2)
    assert c["min_distance_over_d"] > 1 - 1e-9
    assert c["outside"] == 0
    assert c["unsupported"] == 0


def test_holds_is_the_frictionless_two_contact_balance():
    """Analytic cases: a disc in the dip of two touching discs rests; on one disc, or on two
    on the same side of the vertical, it rolls; wedged under an overhang (one contact below
    on one side, one above on the other, less than pi apart through straight down) it
    rests; between two contacts both above its centre it does not."""
    p = np.zeros(2)
    at = lambda *deg: np.array([[math.sin(math.radians(a)), -math.cos(math.radians(a))] for a in deg]) * D  # noqa: E731
    # angles measured from straight down, positive towards +x
    assert holds(p, at(-30, 30))  # the dip of the bottom row
    assert not holds(p, at(30))  # one support
    assert not holds(p, at(20, 60))  # both on the right
    assert holds(p, at(-60, 110))  # below-left and above-right: 170 deg through straight down
    assert not holds(p, at(-100, 100))  # both above the centre: 200 deg
    assert holds(p, at(-90, 45))  # level with it on one side (a wall or a grain), below on the other


def test_deposit_is_a_function_of_its_seed():
    width = 10.5 * D
    a = deposit(200, 0.0, width, D, _floor(width), np.random.default_rng(7))
    b = deposit(200, 0.0, width, D, _floor(width), np.random.default_rng(7))
    c = deposit(200, 0.0, width, D, _floor(width), np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_deposited_column_is_levelled_at_the_lattice_top_inside_the_column():
    """paper_collapse with packing = "deposited": grains between the walls, none above the
    lattice's top layer, and fewer than the lattice's (measured 100 of 110 for seeds 1 and 3:
    the deposit holds vacancies; the bound 0.75-0.97 of the count says it is neither the
    full lattice nor a loose heap). Not a random packing: on the regular bottom row the
    deposit grows the same triangular order (measured bond order |psi6| 0.98-1.0, docs/contact.md
    sec. 14), with vacancies: fewer six-contact grains than the lattice (measured 53 and 20
    of 100 against 80 of 110)."""
    sc = load_scene("paper_collapse", {"geometry.packing": "deposited", "geometry.seed": 3})
    lay = build_layout(sc)
    g, d = sc.geometry, sc.material.grain_diameter
    n_lattice = g.layers * g.per_layer
    top = g.layers * math.sqrt(3) / 2 * d
    assert 0.75 * n_lattice <= lay.x.shape[0] <= 0.97 * n_lattice
    assert lay.x[:, 1].max() <= top * (1 + 1e-12)
    assert lay.x[:, 0].min() >= 0.5 * d * (1 - 1e-9) and lay.x[:, 0].max() <= lay.column_width - 0.5 * d * (1 - 1e-9)
    allc = np.vstack([lay.bottom, lay.x])
    contacts = [(np.hypot(*(allc - p).T) < d * (1 + 1e-6)).sum() - 1 for p in lay.x]
    assert np.mean(np.asarray(contacts) == 6) < 0.6  # the lattice: 80 of 110 (0.73)
    fx = lay.bottom[:, 0]
    assert check_deposit(lay.x, 0.0, lay.column_width, d, fx[fx < lay.column_width + d])["min_distance_over_d"] > 1 - 1e-9


def test_deposited_packing_refuses_what_it_cannot_build(tmp_path):
    with pytest.raises(ValueError, match=r"geometry\.packing: 'deposited' is built for 2D"):
        build_layout(load_scene("collapse_3d", {"geometry.packing": "deposited"}))
    text = (Path(__file__).parent.parent / "configs" / "paper_collapse.toml").read_text()
    text = text.replace('"bottom_particles", ', "").replace("[bottom_particles]\n", "")
    text = text.replace("[mirror_walls]\n", "[mirror_walls]\nfloor = true\n")
    (tmp_path / "flat.toml").write_text(text)
    with pytest.raises(ValueError, match=r"geometry\.packing: .*'bottom_particles' is missing"):
        build_layout(load_scene(str(tmp_path / "flat.toml"), {"geometry.packing": "deposited"}))


def test_unknown_packing_is_refused_naming_the_field():
    with pytest.raises(Exception, match="packing"):
        load_scene("paper_collapse", {"geometry.packing": "poured"})
