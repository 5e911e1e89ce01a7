"""The Warp engine against the independent implicit (Newmark) reference on a short model."""

import numpy as np
import pytest

from oclwarp.analysis import lowpass
from oclwarp.model import load_model
from oclwarp.prepare import Preparation
from oclwarp.reference import simulate_reference
from oclwarp.simulate import Scenario, simulate
from oclwarp.tcud import solve_shape


def _agreement(m, speed_kmh, dt_ref):
    shape = solve_shape(m)
    sc = Scenario(speed_kmh / 3.6)
    e = simulate(m, [sc], device="cpu", preparation=Preparation(m, mesh=shape.mesh, shapes={(): shape})).runs[0]
    r = simulate_reference(m, sc, dt_s=dt_ref, shape=shape)
    # mean - 3 sigma is a small difference of two large numbers: judged against the std instead
    worst = max(abs(r.stats[k] - v) / abs(e.stats["std_N"] if k == "stat_min_N" else v)
                for k, v in e.stats.items() if k != "contact_loss_pct")
    a, b = lowpass(e.contact_force_N, 1000.0), lowpass(r.contact_force_N, 1000.0)
    corr = np.corrcoef(a[100:], b[100:])[0, 1]
    return worst, corr


def test_engine_agrees_with_implicit_reference_short_model():
    """3 spans of 1 m elements at 300 km/h: the engine's transverse stiffness damping and single
    Newton correction against the reference's full Rayleigh damping and converged Newmark steps."""
    m = load_model("en50318", 3)
    m = m.with_element_length(1.0)
    worst, corr = _agreement(m, 300.0, 5e-4)
    assert worst < 0.02 and corr > 0.99


@pytest.mark.slow
def test_engine_agrees_with_implicit_reference_3_spans():
    worst, corr = _agreement(load_model("en50318", 3), 320.0, 2.5e-4)
    assert worst < 0.02 and corr > 0.99
