"""Analysis on signals with known answers: statistics, PSD peaks, SPWVD ridges, the detector."""
import numpy as np
import pytest

from oclwarp.analysis import contact_stats, lowpass
from oclwarp.analysis.detector import locate_defect
from oclwarp.analysis.psd import find_peaks, welch_psd
from oclwarp.analysis.spwvd import spwvd, wvd

FS = 1000.0
V = 320 / 3.6


def _line_force(x, bump_at=None, bump_N=0.0):
    """A synthetic contact force with span (55 m) and dropper-interval (5.75 m) periodicity."""
    local = x % 55.0  # droppers repeat span by span
    f = 150 + 30 * np.cos(2 * np.pi * x / 55.0) + 8 * np.cos(2 * np.pi * (local - 4.5) / 5.75)
    if bump_at is not None:
        f += bump_N * np.exp(-0.5 * ((x - bump_at) / 1.5) ** 2)
    return f


def test_stats_of_a_known_signal():
    t = np.arange(0, 4, 1 / FS)
    x = V * t
    f = 120 + 40 * np.sin(2 * np.pi * x / 25.0) + 5 * np.sin(2 * np.pi * 80 * t)  # 80 Hz is filtered out
    up = np.zeros((t.size, 3))
    up[:, 1] = 0.03 * np.sin(t)
    s = contact_stats(t, x, f, FS, (50.0, 300.0), up, np.array([0.0, 100.0, 400.0]))
    assert s["mean_N"] == pytest.approx(120, abs=0.5)
    assert s["std_N"] == pytest.approx(40 / np.sqrt(2), rel=0.01)
    assert s["max_N"] == pytest.approx(160, abs=0.5) and s["min_N"] == pytest.approx(80, abs=0.5)
    assert s["stat_max_N"] == pytest.approx(s["mean_N"] + 3 * s["std_N"])
    assert s["contact_loss_pct"] == 0.0
    assert s["max_uplift_mm"] == pytest.approx(30.0, abs=0.01)
    f2 = f.copy()
    f2[(x >= 100) & (x < 125)] = 0.0  # 25 m of 250 m without contact
    assert contact_stats(t, x, f2, FS, (50.0, 300.0))["contact_loss_pct"] == pytest.approx(10.0, abs=0.2)


def test_lowpass_is_zero_phase():
    t = np.arange(0, 5, 1 / FS)
    x = np.sin(2 * np.pi * 2.0 * t)
    y = lowpass(x + 0.5 * np.sin(2 * np.pi * 100 * t), FS)
    assert np.abs(y - x)[500:-500].max() < 0.01


def test_psd_finds_span_and_dropper_wavelengths():
    x = np.arange(0, 550, V / FS)
    spec = welch_psd(_line_force(x), FS, V)
    peaks = find_peaks(spec, 55.0, 5.75)
    near = {p.near: p for p in peaks}
    assert near["span"].wavelength_m == pytest.approx(55.0, rel=0.05)
    # span-periodic droppers: the component sits on the span harmonic nearest 55/5.75 = 9.57
    assert near["dropper interval"].wavelength_m == pytest.approx(5.75, rel=0.06)
    assert spec.spatial_frequency_per_m[np.argmax(spec.power)] == pytest.approx(1 / 55.0, rel=0.05)


def test_spwvd_tone_ridge_within_one_bin():
    fs, t = 200.0, np.arange(4000) / 200.0
    tf = spwvd(np.cos(2 * np.pi * 15.5 * t), fs)
    ridge = tf.frequency_hz[np.argmax(tf.power[400:-400], axis=1)]
    assert np.abs(ridge - 15.5).max() <= fs / (2 * 256)


def test_spwvd_chirp_follows_instantaneous_frequency():
    fs, t = 200.0, np.arange(6000) / 200.0
    T = t[-1]
    x = np.cos(2 * np.pi * (5 * t + 0.5 * (20 / T) * t**2))  # 5 -> 25 Hz
    tf = spwvd(x, fs)
    ridge = tf.frequency_hz[np.argmax(tf.power, axis=1)]
    inst = 5 + 20 * t / T
    assert np.abs(ridge - inst)[600:-600].max() < 0.5


def test_spwvd_suppresses_cross_terms():
    fs, t = 200.0, np.arange(4000) / 200.0
    x = np.cos(2 * np.pi * 10 * t) + np.cos(2 * np.pi * 30 * t)
    ratios = []
    for tf in (spwvd(x, fs), wvd(x, fs)):
        P = tf.power[400:-400]
        k_mid, k_auto = (np.argmin(np.abs(tf.frequency_hz - f)) for f in (20, 10))
        ratios.append(np.abs(P[:, k_mid]).max() / np.abs(P[:, k_auto]).max())
    assert ratios[0] < 0.05 < 1.0 < ratios[1]


def test_spwvd_chunks_do_not_change_the_result():
    rng = np.random.default_rng(0)
    x = rng.normal(size=3000)
    a = spwvd(x, 200.0, chunk=512).power
    b = spwvd(x, 200.0, chunk=10000).power
    assert np.allclose(a, b, atol=1e-9 * np.abs(b).max())


@pytest.mark.parametrize("use_reference", [True, False])
def test_detector_locates_a_local_disturbance(use_reference):
    x = np.arange(0, 550, V / FS)
    healthy = _line_force(x)
    sick = _line_force(x, bump_at=300.0, bump_N=15.0)
    ref = (x, healthy) if use_reference else None
    d = locate_defect(x, sick, FS, span_m=55.0, dropper_interval_m=5.75, reference=ref, section=(110, 440))
    assert d.flagged and abs(d.location_m - 300.0) < 5.75
    h = locate_defect(x, healthy + 0.3 * np.sin(2 * np.pi * x / 7.3), FS, span_m=55.0, dropper_interval_m=5.75,
                      reference=ref, section=(110, 440))
    assert not h.flagged


def test_a_line_of_60_m_spans_and_7_droppers_is_analysed_with_its_own_wavelengths(tmp_path):
    """The line's geometry comes from its model (or the run file), never from en50318's numbers:
    a run file of a 60 m span line with 7 droppers 8 m apart carries them, and the PSD marks
    60 m and 8 m."""
    import dataclasses

    from oclwarp.analysis.trace import LineGeometry, analyse_trace, load_trace
    from oclwarp.model import load_model
    from oclwarp.simulate import Scenario, simulate

    m = load_model("en50318", 3)
    c = dataclasses.replace(m.catenary, span_length_m=60.0, dropper_positions_m=(6.0, 14.0, 22.0, 30.0, 38.0, 46.0, 54.0),
                            dropper_presag_m=(0.0, 0.02, 0.04, 0.05, 0.04, 0.02, 0.0))
    assert c.dropper_interval_m == 8.0
    run = simulate(dataclasses.replace(m, catenary=c), [Scenario(300 / 3.6)], device="cpu", duration_s=0.3,
                   section_m=(60.0, 120.0))
    path = tmp_path / "run.npz"
    run.save(path)
    assert load_trace(str(path)).geometry == LineGeometry(60.0, 8.0)
    # a synthetic trace of that line: span and dropper-interval components
    x = np.arange(0, 660, V / FS)
    f = 150 + 30 * np.cos(2 * np.pi * x / 60.0) + 10 * np.cos(2 * np.pi * x / 8.0)
    np.savez(tmp_path / "trace.npz", t_s=np.arange(x.size) / FS, x_m=x, contact_force_N=f, speed_m_s=V)
    rep = analyse_trace(load_trace(str(tmp_path / "trace.npz")), geometry=c).report()
    near = {p["marks"]: p["wavelength_m"] for p in rep["psd"]["peaks"] if p["marks"]}
    assert near["span"] == pytest.approx(60.0, rel=0.05) and near["dropper interval"] == pytest.approx(8.0, rel=0.05)
    assert rep["span_m"] == 60.0 and rep["dropper_interval_m"] == 8.0


def test_a_batch_filtered_in_one_call_equals_each_trace_filtered_alone():
    """`Filtered.of_batch` (a study's traces in one filter call) gives each trace's filtering bit
    for bit, a NaN in one trace stays in that trace, and the statistics and the detector read a
    given `Filtered` (and a filtered reference) exactly as they read the raw trace."""
    from oclwarp.analysis import Filtered

    t = np.arange(0, 4, 1 / FS)
    x = V * t
    rng = np.random.default_rng(3)
    F = np.stack([_line_force(x, bump_at=150.0 + 20 * k, bump_N=10.0) + rng.normal(0, 2, t.size) for k in range(5)])
    F[2, 3000:] = np.nan  # a diverged instance
    batch = Filtered.of_batch(t, np.stack([x] * 5), F, FS)
    for k in (0, 1, 3, 4):
        alone = Filtered.of(t, x, F[k], FS)
        assert np.array_equal(batch[k].force_N, alone.force_N) and np.array_equal(batch[k].x_m, alone.x_m)
        assert np.isfinite(batch[k].force_N).all()
        assert contact_stats(t, x, F[k], FS, (50.0, 300.0), filtered=batch[k]) == contact_stats(t, x, F[k], FS,
                                                                                                 (50.0, 300.0))
    assert np.isnan(batch[2].force_N).any()
    ref = (x, _line_force(x))
    raw = locate_defect(x, F[0], FS, span_m=55.0, dropper_interval_m=5.75, reference=ref)
    pre = locate_defect(x, F[0], FS, span_m=55.0, dropper_interval_m=5.75, reference=Filtered.of(t, *ref, FS),
                        filtered=batch[0])
    assert raw.flagged and raw.location_m == pre.location_m and raw.score == pre.score
    assert abs(raw.location_m - 150.0) < 5.75
