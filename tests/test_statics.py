"""Static elasticity: linear in the probe force, softest near mid-span, stiffer at supports."""
import numpy as np
import pytest

from oclwarp.statics import elasticity, static_equilibrium

from conftest import shape_of


@pytest.fixture(scope="module")
def short():
    return shape_of("en50318", 3)


def test_no_load_stays_at_tcud_shape(short):
    X, _ = static_equilibrium(short)
    assert np.abs(X - short.X).max() < 1e-9


def test_elasticity_linear_and_softest_mid_span(short):
    e5 = np.array([p.elasticity_mm_per_N for p in elasticity(short, 2, 5.0)])
    e10 = np.array([p.elasticity_mm_per_N for p in elasticity(short, 2, 10.0)])
    assert np.abs(e10 - e5).max() / e5.max() < 0.01
    assert np.argmax(e10) == 5  # dropper 5 (points: support, droppers 1-9, support)
    assert e10[0] < e10[5] and e10[-1] < e10[5]
    assert np.abs(e10[1:10] - e10[1:10][::-1]).max() < 1e-3 * e10.max()
    assert 0.1 < e10[5] < 1.0  # mm/N: the range of real simple catenaries
