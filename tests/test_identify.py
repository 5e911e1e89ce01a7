"""Defect identification from a trace: its pieces against exact answers, and end to end on a
short line (a trace the identifier is not told the defect of, with noise and a speed error)."""
import json
import math

import numpy as np
import pytest

from oclwarp import identify as ident
from oclwarp.analysis.trace import Trace
from oclwarp.cli import main
from oclwarp.errors import OptionError
from oclwarp.model import Defect, load_model, model_to_toml
from oclwarp.simulate import Scenario, simulate


def test_parabola_through_three_points_is_exact():
    z = np.array([-1.0, 0.5, 2.0])
    m = 3.0 * (z - 0.7) ** 2 + 11.0
    zs, ms, a = ident._parabola_min(z, m)
    assert zs == pytest.approx(0.7, abs=1e-12) and ms == pytest.approx(11.0, abs=1e-12) and a == pytest.approx(3.0)
    # not bracketed: the best point, no curvature
    zs, ms, a = ident._parabola_min(z, -m)
    assert zs in z and math.isnan(a)


def test_residual_correlation_counts_the_samples_of_an_ar1_process():
    """The integrated autocorrelation of an AR(1) residual of coefficient phi is (1 + phi) / (1 - phi)
    grid samples per independent sample (within 10 % on 20 000 samples); white noise has one, and
    the floor holds."""
    rng = np.random.default_rng(5)
    for phi in (0.5, 0.8):
        e = np.zeros(20000)
        w = rng.standard_normal(e.size)
        for k in range(1, e.size):
            e[k] = phi * e[k - 1] + w[k]
        assert ident.correlation_samples(e, 1.0) == pytest.approx((1 + phi) / (1 - phi), rel=0.1)
    assert ident.correlation_samples(rng.standard_normal(20000), 1.0) == pytest.approx(1.0, abs=0.05)
    assert ident.correlation_samples(rng.standard_normal(20000), 7.0) == 7.0


def _linear_joint(m=8, k=400, q=2, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, k)
    xs = np.linspace(0, 40.0, m)
    A = np.stack([np.exp(-((t - (i + 0.5) / m) / 0.05) ** 2) for i in range(m)]) * 3e3  # N per m of dz
    N = rng.standard_normal((q, k))
    opts = ident.IdentifyOptions(irregularity_std_m=0.0015, irregularity_corr_m=20.0, dropper_tolerance_m=0.0005)
    joint = ident._JointModel(A, np.zeros_like(A), N, xs, np.full(m, -1.0), np.full(m, 1.0),
                              np.array([0.0, 1.0 / 0.1 ** 2]), opts)
    return joint, A, N, xs, rng


def test_joint_fit_is_the_generalised_least_squares_answer_where_the_model_is_linear():
    """With no quadratic term Gauss-Newton lands on the closed form of the regularised least
    squares: the normal equations of data, irregularity prior and nuisance prior (with its mean),
    solved directly."""
    joint, A, N, xs, rng = _linear_joint()
    r = rng.normal(0, 2.0, A.shape[1]) + A.T @ rng.normal(0, 0.002, len(xs))
    w = 1.0 / 4.0
    m = len(xs)
    E = np.zeros((m, 1))
    E[3, 0] = 1.0
    J = np.concatenate([A, E.T @ A, N])
    P = np.zeros((len(J), len(J)))
    P[:m, :m] = joint.K_inv
    P[m + 1:, m + 1:] = np.diag(joint.theta_precision)
    for mean in (np.zeros(len(N)), np.array([0.0, 0.07])):  # the nuisances' prior about the design, and off it
        joint.theta_mean = mean
        fit = joint.fit(r, np.zeros(len(xs)), [3], w)
        u = np.linalg.solve(w * J @ J.T + P, w * J @ r + P @ np.concatenate([np.zeros(m + 1), mean]))
        assert fit.delta[0] == pytest.approx(u[m], abs=1e-9)
        assert fit.theta == pytest.approx(u[m + 1:], abs=1e-7)
        assert fit.y == pytest.approx(u[:m] + E[:, 0] * u[m], abs=1e-9)


def test_a_fit_about_a_line_run_at_other_nuisances_gives_the_same_answer_where_the_model_is_linear():
    """The refinement's line runs at the nuisances fitted so far (theta0): about it the residual
    is the trace less that line, and the nuisances' prior still holds about the design. Where the
    band is linear both fits are one answer: the same dz, defect and nuisances, to rounding."""
    joint, A, N, xs, rng = _linear_joint()
    r = rng.normal(0, 2.0, A.shape[1]) + A.T @ rng.normal(0, 0.002, len(xs))
    theta0 = rng.normal(0, 0.05, len(N))
    about = joint.linear(A, theta0)
    for defects in ([], [3]):
        ref = joint.fit(r, np.zeros(len(xs)), defects, 0.25)
        fit = about.fit(r - theta0 @ N, np.zeros(len(xs)), defects, 0.25)
        assert fit.theta == pytest.approx(ref.theta, abs=1e-7)
        assert fit.y == pytest.approx(ref.y, abs=1e-9)
        assert fit.delta == pytest.approx(ref.delta, abs=1e-9)
        assert fit.objective == pytest.approx(ref.objective, rel=1e-9)


def test_a_dropper_probed_again_about_its_dz_keeps_the_band_where_its_quadratic_is_the_same():
    """A dropper's quadratic through probes about its fitted dz (the refinement's probes again) is
    the same function as the design's where the band is that quadratic: re-expressed about y1
    (slope there, the same curvature) the model gives the same band differences, dropper by dropper,
    those left about the design included; and the quadratic goes through its three lines."""
    rng = np.random.default_rng(3)
    joint, A, N, xs, _ = _linear_joint(seed=2)
    C = rng.normal(0, 4e5, A.shape)  # N per m^2: a strongly bent effect, as near slack
    lo, hi = np.full(len(xs), -0.004), np.full(len(xs), 0.004)
    quad = joint.about(A, C, lo, hi, np.zeros(len(xs)), np.zeros(len(N)))
    y1 = rng.uniform(-0.003, 0.003, len(xs))
    again = np.arange(len(xs)) % 2 == 0  # every other dropper probed again about y1
    Ag = np.where(again[:, None], A + 2 * y1[:, None] * C, A)
    moved = quad.about(Ag, C, np.where(again, lo - y1, lo), np.where(again, hi - y1, hi), np.where(again, y1, 0.0),
                       np.zeros(len(N)))
    for _ in range(5):
        y, y0 = rng.uniform(-0.004, 0.004, len(xs)), rng.uniform(-0.004, 0.004, len(xs))
        assert moved.g(y) - moved.g(y0) == pytest.approx(quad.g(y) - quad.g(y0), rel=1e-9, abs=1e-9)
        assert moved.slope(y) == pytest.approx(quad.slope(y), rel=1e-9, abs=1e-6)
    a, c = ident._quadratic(np.array([-1.0]), np.array([3.0]), -0.002, 0.004)
    for z, d in ((-0.002, -1.0), (0.004, 3.0)):
        assert a * z + c * z * z == pytest.approx(np.array([d]))


def test_the_droppers_probed_again_are_those_the_line_moves_and_their_neighbours():
    """About an identified line the droppers probed again are those 2 mm or more off the design
    or within a probe step of slack, and the droppers beside them; none where the line is the
    design's far from slack; every one with departure 0."""
    y = np.zeros(9)
    room = np.full(9, 0.010)
    assert not ident.moved_droppers(y, room, 0.004, 0.002).any()
    y[4], room[8] = -0.006, 0.003  # a defect mid-span; the last dropper near slack
    assert np.flatnonzero(ident.moved_droppers(y, room, 0.004, 0.002)).tolist() == [3, 4, 5, 7, 8]
    y[0] = 0.0019  # under the departure: left to its design quadratic
    assert not ident.moved_droppers(y, room, 0.004, 0.002)[0]
    assert ident.moved_droppers(np.zeros(9), np.full(9, 0.01), 0.004, 0.0).all()


def test_a_defect_on_an_irregular_line_is_told_apart_and_its_sigma_holds():
    """Lines drawn from the fit's own prior (irregularity at every dropper) with one dropper off by
    5 mm on top: the defect's hypothesis lowers the objective far more than any healthy dropper's
    does on the healthy lines (a chi-square of one degree of freedom: 99 % below 11), and its dz is
    inside one sigma in about two thirds of 300 draws and inside three in all but a few."""
    joint, A, N, xs, rng = _linear_joint(seed=1)
    K = np.linalg.inv(joint.K_inv)
    L = np.linalg.cholesky(K)
    w = 1.0 / 4.0
    inside1 = inside3 = 0
    healthy_drops = []
    draws = 300
    for n in range(draws):
        z = L @ rng.standard_normal(len(xs))
        noise = rng.normal(0, 2.0, A.shape[1])
        r_h = A.T @ z + noise
        h0 = joint.fit(r_h, np.zeros(len(xs)), [], w).objective
        healthy_drops.append(max(h0 - joint.fit(r_h, np.zeros(len(xs)), [i], w).objective for i in range(len(xs))))
        d = np.zeros(len(xs))
        d[4] = -0.005
        fit = joint.fit(A.T @ (z + d) + noise, np.zeros(len(xs)), [4], w)
        err = abs(fit.delta[0] + 0.005) / fit.delta_sigma[0]
        inside1 += err <= 1
        inside3 += err <= 3
    assert 0.6 <= inside1 / draws <= 0.76 and inside3 / draws >= 0.99
    # the largest of 8 chi-square(1) drops: its 99 % point is about 11.3
    assert np.quantile(healthy_drops, 0.95) < 11.3


def test_noise_estimate_recovers_white_noise_on_a_line_with_its_own_dynamics():
    """The trace's noise is judged above 50 Hz against the healthy line: a 5 N white noise on a
    force with span and dropper content is found within 5 %, and a local defect residual does
    not move it much (median absolute deviation)."""
    rate, v = 1000.0, 320 / 3.6
    t = np.arange(0, 3.0, 1 / rate)
    x = 50 + v * t
    line = 170 + 30 * np.sin(2 * np.pi * x / 55) + 10 * np.sin(2 * np.pi * x / 5.75)
    healthy = type("Run", (), {"x_m": x, "contact_force_N": line})
    rng = np.random.default_rng(3)
    bump = 25 * np.exp(-((x - 200) / 2.0) ** 2)  # a defect's local residual
    for extra in (0.0, bump):
        tr = Trace(t, x, line + extra + rng.normal(0, 5.0, t.size), rate, v)
        assert ident._noise_rms(tr, healthy, (120.0, 280.0)) == pytest.approx(5.0, rel=0.05)


def test_the_band_keeps_what_a_defect_changes_and_weighs_its_samples():
    """White noise through the comparison band keeps the share of its variance that a 20 Hz
    low-pass keeps (2 fc / rate, within the filter's roll-off), and a step of position grid does
    not change the band of a smooth force."""
    rate, v = 1000.0, 320 / 3.6
    x = 50 + v * np.arange(0, 3.0, 1 / rate)
    band = ident._Band(x[0], x[-1], (150.0, 250.0), 0.1, 20.0 / v)
    assert band.white_gain(x) == pytest.approx(2 * 20 / rate, rel=0.25)
    f = 170 + 30 * np.sin(2 * np.pi * x / 55)
    fine = ident._Band(x[0], x[-1], (150.0, 250.0), 0.05, 20.0 / v)
    assert np.interp(band.x[band.inside], fine.x[fine.inside], fine(x, f)) == pytest.approx(band(x, f), abs=0.05)


def test_options_out_of_range_are_refused_by_name():
    with pytest.raises(OptionError, match="threshold"):
        ident.IdentifyOptions(threshold=-1.0).check()
    with pytest.raises(OptionError, match="max_defects"):
        ident.IdentifyOptions(max_defects=99).check()
    with pytest.raises(OptionError, match="lead_spans"):
        ident.IdentifyOptions(lead_spans=-1.0).check()
    # a script's --option NAME=VALUE: typed as the default, checked, a wrong name or value refused
    got = ident.IdentifyOptions.parse(["speed_probe=0.001", "max_defects=2"], lead_spans=4.0)
    assert (got.speed_probe, got.max_defects, got.lead_spans) == (0.001, 2, 4.0) and isinstance(got.max_defects, int)
    with pytest.raises(OptionError, match="the name one of speed_span"):
        ident.IdentifyOptions.parse(["speed=1"])
    with pytest.raises(OptionError, match="'x' is not a number"):
        ident.IdentifyOptions.parse(["threshold=x"])
    with pytest.raises(OptionError, match="threshold"):
        ident.IdentifyOptions.parse(["threshold=-1"])


def test_the_lines_start_where_lead_spans_says_and_the_start_moves_the_sections_force():
    """The identifier's line is the run a trace started lead_spans before the section gives (to the
    static start's correction); a start a span later (at 55 m, not the first support) moves the
    section's force by far more than the band's usual noise (1-2 N): the lines must start where
    the trace's run did."""
    m = load_model("en50318", 4).with_element_length(1.0)
    sec, v, f_set = (110.0, 165.0), 320 / 3.6, 150.0
    key = ident._key(v, f_set)
    got = {}
    for lead in (1.0, 3.0):
        lines = ident._Lines(m, sec, "cpu", 64, 1, None, lead)
        try:
            lines.simulate([key])
        finally:
            lines.close()
        got[lead] = lines.runs[key]
    run = simulate(m, [Scenario(v, (), f_set)], device="cpu", section_m=sec, lead_spans=1.0, workers=1).runs[0]
    # the identifier's static start is a correction of its basis start (docs/model.md): 1e-7 N apart
    np.testing.assert_allclose(got[1.0].contact_force_N, run.contact_force_N, rtol=0.0, atol=1e-5)
    step = 1.01 * v / 1000.0  # the first sample, a sample's travel from the start
    assert 55.0 < got[1.0].x_m[0] < 55.0 + step
    assert 0.0 < got[3.0].x_m[0] < step  # three spans before the section: clipped at the first support
    inside = lambda r: np.interp(np.arange(sec[0], sec[1], 0.1), r.x_m, r.contact_force_N)  # noqa: E731
    assert np.sqrt(np.mean((inside(got[1.0]) - inside(got[3.0])) ** 2)) > 3.0


SHORT = dict(spans=6, element_m=0.5, section=(165.0, 220.0))  # the 4th span searched: 9 candidates
FAST = ident.IdentifyOptions(speed_span=0.02, max_defects=2)


def short_line():
    m = load_model("en50318", SHORT["spans"])
    return m.with_element_length(SHORT["element_m"])


def synthetic(model, defect_sets, speed_error, seed=0, section=SHORT["section"]):
    """Traces the identifier is not told about: 5 N white noise, a reported speed off by
    `speed_error`, positions exact and a time axis rebuilt from the reported speed."""
    v = 320 / 3.6
    res = simulate(model, [Scenario(v, d) for d in defect_sets], device="cpu", section_m=section, workers=2)
    rng = np.random.default_rng(seed)
    out = []
    for run, e in zip(res.runs, speed_error):
        vr = v * (1 + e)
        f = run.contact_force_N + rng.normal(0, 5.0, run.contact_force_N.shape)
        out.append(Trace((run.x_m - run.x_m[0]) / vr, run.x_m.copy(), f, res.rate_hz, vr, section))
    return res, out


def save_trace(trace, path):
    np.savez(path, t_s=trace.t_s, x_m=trace.x_m, contact_force_N=trace.force_N, speed_m_s=trace.speed_m_s,
             section_m=np.array(trace.section_m))


# the lines of the end-to-end test: 3 spans in the default run (the middle one searched, the run
# starting at the first support a span before it), the 6 of SHORT as a long validation run
LINES = [pytest.param(dict(spans=3, element_m=0.5, section=(55.0, 110.0)), 2, id="3-spans"),
         pytest.param(SHORT, 4, id="6-spans", marks=pytest.mark.slow)]


@pytest.mark.parametrize("line,span", LINES)
def test_identifies_a_lowered_dropper_and_clears_a_healthy_line(tmp_path, capsys, line, span):
    """A dropper lowered 5 mm (its trace with 5 N noise and a speed reported 1 % high) is found
    exactly, dz within 1 mm and inside three of its sigmas, the speed nearer the truth than the
    report; the healthy line's trace (speed reported 1 % low), through `oclwarp identify --json`,
    gives an empty defects list and the speed nearer the truth than the report."""
    model = load_model("en50318", line["spans"]).with_element_length(line["element_m"])
    true, v_true = Defect(span, 6, -0.005), 320 / 3.6
    _, (faulty, healthy) = synthetic(model, [(true,), ()], [0.01, -0.01], section=line["section"])
    got = ident.identify(faulty, model, device="cpu", workers=2, options=FAST)
    assert [(d.span, d.dropper) for d in got.defects] == [(span, 6)]
    d = got.defects[0]
    assert abs(d.dz_m - true.dz_m) <= 1e-3 and abs(d.dz_m - true.dz_m) <= 3 * d.dz_sigma_m
    # the speed nearer the truth than the report (1 % high): on a 55 m section the force pins the
    # speed about as well as its prior, the report's accuracy (1 % rms), does
    assert abs(got.speed_m_s / v_true - 1) < 0.5 * abs(faulty.speed_m_s / v_true - 1)
    assert got.chi2_final < 0.1 * got.chi2_healthy
    (tmp_path / "model.toml").write_text(model_to_toml(model))
    save_trace(healthy, tmp_path / "healthy.npz")
    assert main(["identify", str(tmp_path / "healthy.npz"), "--model", str(tmp_path / "model.toml"), "--device", "cpu",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["defects"] == [] and abs(rep["speed_kmh"] / 320 - 1) < 0.5 * abs(rep["reported_speed_kmh"] / 320 - 1)
    assert rep["reported_speed_kmh"] == pytest.approx(320 * 0.99) and len(rep["candidates"]) == 9
    assert rep["candidates"][0]["chi2_drop"] < ident.IdentifyOptions().threshold
    # on a plain line the trace sees every searched dropper: the smallest defect each would show
    # (to first order sqrt(threshold) dz_sigma) is within the search, and the found one's above its own
    thr = ident.IdentifyOptions().threshold
    assert rep["unseen"] == [] and got.unseen == []
    for c in got.candidates:
        assert c["detectable_dz_m"] == pytest.approx(thr ** 0.5 * c["dz_sigma_m"]) and c["detectable_dz_m"] < 0.012
    own = next(c for c in got.candidates if (c["span"], c["dropper"]) == (span, 6))
    assert abs(true.dz_m) > own["detectable_dz_m"]
    assert all(0 < c["detectable_dz_mm"] < 12 for c in rep["candidates"])


def test_a_dropper_the_trace_cannot_see_is_never_chosen():
    """The search's decisions on a joint fit with known answers: dropper 0's drop (50) is the
    largest, but its dz_sigma of 5 mm makes the smallest defect that would show there
    sqrt(12) * 5 = 17 mm, beyond the search's 12 mm: it is blind, and dropper 1 (drop 20, sigma
    1 mm) is chosen alone; a blind set passed in is used as it is, and with none blind both pass."""
    from types import SimpleNamespace

    drop = {0: 50.0, 1: 20.0, 2: 5.0}
    sigma = {0: 0.005, 1: 0.001, 2: 0.001}

    class Joint:
        def fit(self, r, y0, chosen, w):
            return SimpleNamespace(objective=100.0 - sum(drop[i] for i in chosen),
                                   delta=np.array([0.004 for _ in chosen]),
                                   delta_sigma=np.array([sigma[i] for i in chosen]), residual=None, hat=0.0)

    t = object.__new__(ident._Target)
    t.o, t.noise, t.gain, t.floor2, t.white_samples, t.searched = ident.IdentifyOptions(), 5.0, 1.0, 0.0, 1.0, [0, 1, 2]
    t._weight = lambda residual, hat: 1.0
    chosen, ranked, _, _, blind = t._select(Joint(), None, None)
    assert chosen == [1] and blind == {0} and [i for i, *_ in ranked] == [0, 1, 2]
    assert ident.detectable_dz(0.005, t.o) == pytest.approx(12 ** 0.5 * 0.005) and 12 ** 0.5 * 0.005 > t.o.dz_max_m
    assert t._select(Joint(), None, None, {1})[0] == [0]
    assert t._select(Joint(), None, None, set())[0] == [0, 1]


@pytest.mark.slow
def test_identifies_two_defects_far_apart():
    model = short_line()
    true = {(4, 2): 0.006, (4, 8): -0.004}
    _, traces = synthetic(model, [tuple(Defect(s, d, z) for (s, d), z in true.items())], [0.01])
    got = ident.identify(traces[0], model, device="cpu", workers=2, options=FAST)
    assert {(d.span, d.dropper) for d in got.defects} == set(true)
    for d in got.defects:
        assert abs(d.dz_m - true[(d.span, d.dropper)]) <= 1e-3


@pytest.mark.slow
def test_over_an_overlap_the_wire_out_of_running_is_unseen():
    """10-span en50318 as two tension sections of 6 spans joined by a 2-span overlap (220-330 m),
    1.0 m elements: a dropper of the wire in running raised 7 mm is found alone (within 1 mm);
    the droppers of each wire where it rises out of running (the outer halves of the overlap) are
    listed unseen, no defect within the search's 12 mm there would show, while every dropper of a
    wire in running would show one of 5 mm."""
    import dataclasses

    from oclwarp.model import Overlap

    m = load_model("en50318").with_element_length(1.0)
    m = dataclasses.replace(m, catenary=dataclasses.replace(m.catenary, tension_sections=(6, 6),
                                                            overlap=Overlap(spans=2)))
    sec = tuple(m.catenary.overlaps_m[0])
    v = 320 / 3.6
    truth = simulate(m, [Scenario(v, (Defect(5, 4, 0.007),))], device="cpu", section_m=sec, workers=2)
    run = truth.runs[0]
    f = run.contact_force_N + np.random.default_rng(1).normal(0.0, 5.0, run.contact_force_N.shape)
    vr = 1.005 * v
    got = ident.identify(Trace((run.x_m - run.x_m[0]) / vr, run.x_m.copy(), f, truth.rate_hz, vr, sec), m,
                         device="cpu", workers=2)
    assert [(d.span, d.dropper) for d in got.defects] == [(5, 4)] and abs(got.defects[0].dz_m - 0.007) <= 1e-3
    unseen = {(u["span"], u["dropper"]) for u in got.unseen}
    # span 5: section 1's wire (droppers 10-18) comes down to the overlap's middle; span 6: section
    # 0's wire (droppers 1-9) rises from it
    assert {(5, d) for d in range(10, 15)} | {(6, d) for d in range(4, 10)} <= unseen
    assert unseen <= {(5, d) for d in range(10, 19)} | {(6, d) for d in range(1, 10)}
    running = [c for c in got.candidates if (c["span"] == 5) == (c["dropper"] <= 9)]
    assert len(running) == 18 and all(c["detectable_dz_m"] < 0.005 for c in running)


def test_the_text_gives_the_sections_detection_limit_from_the_droppers_it_sees():
    """`identify`'s text says the smallest defect the trace would show, lowest to highest over the
    searched droppers it sees (the unseen left out, and any without a limit), and the band's noise
    it stands on: what its "no defect" means; a section whose droppers it sees none of says so."""
    from oclwarp.cli.identify import _limit, _text

    cand = lambda d, z: {"span": 4, "dropper": d, "detectable_dz_mm": z}  # noqa: E731
    rep = {"candidates": [cand(1, 3.4), cand(2, 2.3), cand(3, None), cand(4, 1.1)], "unseen": [{"span": 4, "dropper": 4}],
           "band_sigma_N": 13.34, "defects": [], "speed_kmh": 320.0, "reported_speed_kmh": 323.2, "set_force_N": 169.3,
           "chi2_healthy": 80.0, "chi2_final": 70.0, "independent_samples": 120.0, "lines_simulated": 66, "wall_s": 9.0}
    limit = "detection limit 2.3-3.4 mm at the droppers it sees, on the band's noise of 13.3 N"
    assert _limit(rep) == limit
    assert _text(rep).splitlines()[0].startswith("no defect: ") and _text(rep).splitlines()[1] == limit
    rep["unseen"] += [{"span": 4, "dropper": d} for d in (1, 2)]
    assert _limit(rep) == "the trace sees none of the section's droppers"


def test_cli_reads_a_run_and_refuses_what_it_cannot_use(tmp_path, capsys):
    """identify on a run file that does not cover the searched section names what it needs;
    a bad speed or lead is refused by name (exit 2, nothing written)."""
    model = short_line()
    path = tmp_path / "model.toml"
    path.write_text(model_to_toml(model))
    res = simulate(model, [Scenario(320 / 3.6)], device="cpu", section_m=(55.0, 110.0), workers=1, duration_s=0.5)
    res.save(tmp_path / "run.npz")
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(path), "--section", "165", "220",
                 "--device", "cpu"]) == 2
    assert "the trace covers" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(path), "--speed", "-5", "--device", "cpu"]) == 2
    assert "--speed -5 km/h is out of range" in capsys.readouterr().err
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(path), "--lead-spans", "-1", "--device",
                 "cpu"]) == 2
    assert "--lead-spans -1.0 is out of range: allowed 0 .. 1000 spans" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.toml", "run.npz"]


@pytest.mark.slow
def test_a_whole_inspection_run_gives_one_table_of_suspects(tmp_path, capsys):
    """An 8-span line run end to end with one dropper of span 5 raised 7 mm: `--whole-run`
    searches both two-span sections the trace covers (110-220 and 220-330 m) in the same batches
    and its table names that dropper alone, in the second section, by its supports; the CSV
    holds the same row."""
    model = load_model("en50318", 8).with_element_length(1.0)
    v = 320 / 3.6
    res = simulate(model, [Scenario(v, (Defect(5, 4, 0.007),))], device="cpu", section_m=(110.0, 330.0), workers=2)
    run = res.runs[0]
    f = run.contact_force_N + np.random.default_rng(4).normal(0, 5.0, run.contact_force_N.shape)
    save_trace(Trace((run.x_m - run.x_m[0]) / v, run.x_m.copy(), f, res.rate_hz, v, (110.0, 330.0)),
               tmp_path / "run.npz")
    (tmp_path / "model.toml").write_text(model_to_toml(model))
    assert main(["identify", str(tmp_path / "run.npz"), "--model", str(tmp_path / "model.toml"), "--device", "cpu",
                 "--whole-run", "--csv", str(tmp_path / "suspects.csv"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [s["section_m"] for s in rep["sections"]] == [[110.0, 220.0], [220.0, 330.0]]
    assert [(r["span"], r["dropper"], r["support_before"], r["support_after"], r["section_x0_m"]) for r in rep["suspects"]] \
        == [(5, 4, 4, 5, 220.0)]
    assert abs(rep["suspects"][0]["dz_mm"] - 7.0) <= 3 * rep["suspects"][0]["dz_sigma_mm"]
    rows = (tmp_path / "suspects.csv").read_text().splitlines()
    assert rows[0].split(",") == list(ident.SUSPECT_COLUMNS) and len(rows) == 2 and rows[1].startswith("220.0,330.0,5,4,4,5,")


def test_an_inspection_run_is_cut_into_the_sections_it_covers_and_its_suspects_are_one_table():
    """The sections of a run: two spans, support to support, each with its search margins inside
    the trace; none is an error that says what the trace covers. The table: every section's
    defects in order along the line, with their supports."""
    model = load_model("en50318", 8)
    run = lambda x0, x1: type("T", (), {"x_m": np.array([x0, x1])})  # noqa: E731
    assert ident.inspection_sections(run(0.0, 440.0), model) == [(110.0, 220.0), (220.0, 330.0)]
    assert ident.inspection_sections(run(0.0, 330.0), model) == [(110.0, 220.0)]  # 330 + 7.9 m is not covered
    assert ident.inspection_sections(run(0.0, 440.0), model, 1) == [(55.0 * k, 55.0 * (k + 1)) for k in range(1, 7)]
    with pytest.raises(OptionError, match="the trace covers 100.0 .. 200.0 m"):
        ident.inspection_sections(run(100.0, 200.0), model)
    mk = lambda sec, ds: type("R", (), {"section_m": sec, "defects": ds})  # noqa: E731
    d = lambda s, k, x: ident.FoundDefect(s, k, x, -0.005, 0.001, 30.0, 0.99, -0.0055)  # noqa: E731
    rows = ident.suspects([mk((220.0, 330.0), [d(5, 4, 241.75)]), mk((110.0, 220.0), [d(3, 2, 120.25), d(4, 9, 215.5)])])
    assert [(r["span"], r["dropper"], r["support_before"], r["support_after"], r["section_x0_m"]) for r in rows] == \
        [(3, 2, 2, 3, 110.0), (4, 9, 3, 4, 110.0), (5, 4, 4, 5, 220.0)]
    assert set(rows[0]) == set(ident.SUSPECT_COLUMNS) and rows[0]["dz_mm"] == -5.0
