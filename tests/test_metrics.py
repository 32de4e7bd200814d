"""The reduced quantities behind the headline numbers (sph_service.engine.metrics) on
hand-built layouts whose answers follow by hand: runout (farthest grain, connected
front), connected components, final height, surface profile, angle of repose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sph_service.engine import metrics as mx

D = 0.016
V = math.sqrt(3) / 2 * D  # vertical layer spacing of the hexagonal packing


def hex_heap(widths, x0=0.0):
    """Layers j = 0, 1, ... of ``widths[j]`` touching grains (r = d), layer j at height
    (j + 1) V, even layers starting at x0 + d, odd ones at x0 + d/2 (assembly.geometry)."""
    pts = []
    for j, n in enumerate(widths):
        off = D if j % 2 == 0 else 0.5 * D
        pts += [(x0 + off + i * D, (j + 1) * V) for i in range(n)]
    return np.array(pts)


def test_runout_and_front_with_a_stray_grain():
    heap = hex_heap([6, 5, 4])  # rightmost grain of the deposit: layer 0 at x = 6 d
    stray = np.array([[20 * D, V]])  # 14 d beyond it: not part of the deposit
    x = np.vstack([heap, stray])
    # closed forms: pytest.approx's default is round-off room (tests/conftest.py); measured 0
    assert mx.runout(x, D) == pytest.approx(20.5 * D)
    front, n = mx.deposit_front(x, D)
    assert front == pytest.approx(6.5 * D) and n == len(heap)
    assert mx.runout(heap, D) == pytest.approx(6.5 * D)


def test_connected_components():
    # three chains: spacing 1.2 d inside (connected at 1.25 d), 1.3 d gaps between them
    xs = [0.0, 1.2, 2.4, 3.7, 4.9, 6.2]
    x = np.array([[v * D, V] for v in xs])
    labels = mx.connected_components(x, 1.25 * D)
    assert len(set(labels)) == 3
    assert labels[0] == labels[1] == labels[2] != labels[3] == labels[4] != labels[5]
    # one radius decides: at 1.35 d all are one component, at 1.1 d all are apart
    assert len(set(mx.connected_components(x, 1.35 * D))) == 1
    assert len(set(mx.connected_components(x, 1.1 * D))) == 6
    # a diagonal chain (the radius is Euclidean, not per axis): steps (0.9 d, 0.9 d) = 1.27 d
    diag = np.array([[i * 0.9 * D, i * 0.9 * D] for i in range(4)])
    assert len(set(mx.connected_components(diag, 1.25 * D))) == 4
    assert len(set(mx.connected_components(diag, 1.3 * D))) == 1


def test_largest_component_is_the_deposit():
    small = hex_heap([3])  # 3 grains
    big = hex_heap([5, 4], x0=10 * D)  # 9 grains, farther out
    front, n = mx.deposit_front(np.vstack([small, big]), D)
    assert n == 9 and front == pytest.approx(10 * D + 5.5 * D)


def test_final_height():
    x = hex_heap([5, 4, 3])  # top layer's centres at 3 V
    assert mx.height(x, D) == pytest.approx(3 * V + 0.5 * D)
    assert mx.height(hex_heap([1]), D) == pytest.approx(V + 0.5 * D)


def test_surface_profile():
    # shifted by d/4 so that no centre lies on a bin edge: layer 0 at 1.25 .. 6.25 d,
    # layer 1 at 0.75 .. 4.75 d, layer 2 at 1.25 .. 4.25 d
    x = hex_heap([6, 5, 4], x0=0.25 * D)
    prof = np.array(mx.surface_profile(x, D, 8 * D))
    assert prof.shape == (8, 2)
    assert np.allclose(prof[:, 0], (np.arange(8) + 0.5) * D)
    top = 0.5 * D
    # bin i holds the centres in [i d, (i + 1) d); an empty bin reads 0
    want = [2 * V + top, 3 * V + top, 3 * V + top, 3 * V + top, 3 * V + top, V + top, V + top, 0.0]
    assert np.allclose(prof[:, 1], want)


def test_repose_angle_of_a_straight_flank():
    """One grain per bin on a line of slope -tan 30 deg (successive grains 1.155 d apart:
    one connected chain), plus a stray grain that would flatten the fit: 30 deg exactly
    (to round-off: measured 7e-15 deg, 2026-12-18; bound 1e-9)."""
    s = math.tan(math.radians(30.0))
    x = np.array([[(i + 0.5) * D, 10 * D - i * D * s] for i in range(16)])
    assert mx.repose_angle(x, D) == pytest.approx(30.0, abs=1e-9)
    stray = np.array([[40 * D, 8 * D]])
    assert mx.repose_angle(np.vstack([x, stray]), D) == pytest.approx(30.0, abs=1e-9)


def test_repose_angle_of_a_hexagonal_staircase():
    """Layers each 2 grains shorter than the one below: the flank rises V per 2 d, so
    atan(V / 2d) = atan(sqrt 3 / 4) = 23.4 deg; the staircase's bins are fitted by a line,
    which the discrete steps put near it: measured -0.49 deg; bound 1 deg (2x: where
    the bins cut the steps depends on the fit window)."""
    x = hex_heap([24 - 2 * j for j in range(11)])
    assert mx.repose_angle(x, D) == pytest.approx(math.degrees(math.atan(math.sqrt(3) / 4)), abs=1.0)


def test_repose_angle_of_a_flat_layer_and_a_rising_flank():
    assert mx.repose_angle(hex_heap([20]), D) == 0.0  # under 3 bins in the band
    s = math.tan(math.radians(20.0))
    rising = np.array([[(i + 0.5) * D, 2 * D + i * D * s] for i in range(16)])
    assert mx.repose_angle(rising, D) == 0.0  # the peak is the last bin: no front flank
