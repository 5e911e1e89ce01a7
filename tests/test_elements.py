"""Element laws: closed-form elastic catenary, finite-difference Jacobians, round trips."""
import numpy as np
import pytest
from scipy.optimize import brentq

from oclwarp import elements as el

EA, W = 1.5e7, 1.35 * 9.81  # contact wire


def irvine(H, V, s, EA, w):
    """Elastic catenary (Irvine 1981) from node I: support force on the element (-H, 0, V)."""
    Ti = np.hypot(H, V)
    Ts = np.hypot(H, V - w * s)
    x = H * s / EA + H / w * (np.arcsinh(V / H) - np.arcsinh((V - w * s) / H))
    z = (Ts - Ti) / w - (V * s - 0.5 * w * s * s) / EA
    return np.array([x, 0.0, z])


@pytest.mark.parametrize("H,V,L0", [(22000.0, 400.0, 55.0), (22000.0, -3000.0, 55.0), (500.0, 200.0, 10.0),
                                    (16000.0, 1.0, 0.5)])
def test_lengths_match_elastic_catenary(H, V, L0):
    l = el.cable_lengths(np.array([-H, 0.0, V]), L0, EA, W)
    ref = irvine(H, V, L0, EA, W)
    assert np.abs(l - ref).max() / np.linalg.norm(ref) < 1e-9


def test_level_span_sag_and_end_forces():
    """One 55 m cable between two level supports: solve the end forces from the chord, compare
    with the closed form (H from a scalar root, V = half the weight) and its mid-span sag."""
    L0, span = 55.0, 55.0 + 22000.0 / EA * 55.0
    f, _ = el.cable_forces(np.array([span, 0.0, 0.0]), L0, EA, W, rtol=1e-13)
    H = brentq(lambda H: irvine(H, 0.5 * W * L0, L0, EA, W)[0] - span, 1e3, 1e5, xtol=1e-12, rtol=1e-15)
    assert abs(-f[0] - H) / H < 1e-9
    assert abs(f[2] - 0.5 * W * L0) / (0.5 * W * L0) < 1e-9
    assert abs(f[1]) < 1e-9 * H
    # the first half of the cable is itself an element under the same end force: its end is mid-span
    mid = el.cable_lengths(f, 0.5 * L0, EA, W)
    sag_ref = -irvine(H, 0.5 * W * L0, 0.5 * L0, EA, W)[2]
    assert abs(-mid[2] - sag_ref) / sag_ref < 1e-9
    assert 0.2 < sag_ref < 0.3  # w L^2 / 8H = 0.227 m for a sanity bound


def _random_cables(n=20, seed=1):
    rng = np.random.default_rng(seed)
    l0 = rng.uniform(0.3, 60.0, n)
    H = rng.uniform(200.0, 30000.0, n)
    V = rng.uniform(-0.5, 1.5, n) * W * l0 + rng.uniform(-200, 200, n)
    ang = rng.uniform(0, 2 * np.pi, n)
    f = np.stack([-H * np.cos(ang), -H * np.sin(ang), V], axis=1)
    return f, l0


def test_flexibility_against_finite_differences():
    f, l0 = _random_cables()
    F, dl_dl0 = el.cable_flexibility(f, l0, EA, W)
    for i in range(3):
        h = 1e-6 * np.linalg.norm(f, axis=1)
        d = np.zeros_like(f)
        d[:, i] = h
        fd = (el.cable_lengths(f + d, l0, EA, W) - el.cable_lengths(f - d, l0, EA, W)) / (2 * h[:, None])
        assert np.abs(fd - F[:, :, i]).max() / np.abs(F).max() < 1e-6
    h = 1e-6 * l0
    fd = (el.cable_lengths(f, l0 + h, EA, W) - el.cable_lengths(f, l0 - h, EA, W)) / (2 * h[:, None])
    assert np.abs(fd - dl_dl0).max() / np.abs(dl_dl0).max() < 1e-6
    assert np.allclose(F, np.swapaxes(F, 1, 2), rtol=0, atol=1e-15 * np.abs(F).max())


def test_stiffness_against_finite_differences():
    f, l0 = _random_cables(8, seed=2)
    l = el.cable_lengths(f, l0, EA, W)
    K, KL = el.cable_stiffness(f, l0, EA, W)
    for i in range(3):
        h = 1e-7 * np.linalg.norm(l, axis=1)
        d = np.zeros_like(l)
        d[:, i] = h
        fp, _ = el.cable_forces(l + d, l0, EA, W, f)
        fm, _ = el.cable_forces(l - d, l0, EA, W, f)
        fd = (fp - fm) / (2 * h[:, None])
        err = np.abs(fd - K[:, :, i]).max(axis=1) / np.abs(K).max(axis=(1, 2))
        assert err.max() < 1e-6
    h = 1e-7 * l0
    fd = (el.cable_forces(l, l0 + h, EA, W, f)[0] - el.cable_forces(l, l0 - h, EA, W, f)[0]) / (2 * h[:, None])
    assert (np.abs(fd - KL).max(axis=1) / np.abs(KL).max(axis=1)).max() < 1e-6


def test_forces_distances_forces_round_trip():
    f, l0 = _random_cables(50, seed=3)
    l = el.cable_lengths(f, l0, EA, W)
    g, iters = el.cable_forces(l, l0, EA, W)  # from the straight-bar guess
    assert np.abs(g - f).max() / np.abs(f).max() < 1e-9
    assert iters < 50


def test_forces_of_a_batch_equal_each_element_solved_alone():
    """The Newton iterates only the elements still moving: elements warm-started at their
    solution, near it and from the straight bar converge at different iterations, and each one
    must still get its own force (a mixed-up subset would hand one element another's)."""
    f, l0 = _random_cables(30, seed=5)
    l = el.cable_lengths(f, l0, EA, W)
    guess = el.cable_straight_guess(l, l0, EA, W)
    guess[:10] = f[:10]  # at the solution: done after one iteration
    guess[10:20] = f[10:20] * (1 + 1e-4)  # near it: two or three
    g, iters = el.cable_forces(l, l0, EA, W, guess)
    assert iters > 3  # the straight-bar starts keep iterating after the others stopped
    alone = np.array([el.cable_forces(l[k], l0[k], EA, W, guess[k])[0] for k in range(len(f))])
    assert np.abs(g - alone).max() <= 1e-12 * np.abs(f).max()
    assert np.abs(g - f).max() / np.abs(f).max() < 1e-9


def test_a_vertical_cable_is_the_limit_of_ever_steeper_ones():
    """An end force with no horizontal part (J straight above I) gives finite lengths and
    flexibility with no warning (the law's quotients of the branch not taken would divide 0 by 0),
    the limit of steeper and steeper elements."""
    import warnings

    l0, f = np.array([1.0]), np.array([[0.0, 0.0, -5000.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vertical = el.cable_lengths(f, l0, EA, W)
        F, dl0 = el.cable_flexibility(f, l0, EA, W)
    assert np.all(np.isfinite(vertical)) and np.all(np.isfinite(F)) and np.all(np.isfinite(dl0))
    assert vertical[0, 2] > l0[0]  # J above I, the element stretched
    # across the line a taut string's compliance, its length over its tension (its weight
    # changes the tension along it by w l0 / T, 0.3 %)
    assert np.allclose([F[0, 0, 0], F[0, 1, 1]], -l0[0] / 5000.0, rtol=1e-2)
    for h in (1e-3, 1e-6, 1e-9):
        steep = el.cable_lengths(np.array([[h, 0.0, -5000.0]]), l0, EA, W)
        Fs, _ = el.cable_flexibility(np.array([[h, 0.0, -5000.0]]), l0, EA, W)
        assert np.abs(steep - vertical).max() <= 1e-3 * h
        assert np.allclose(Fs, F, rtol=1e-6, atol=1e-6 * np.abs(F).max())


def test_phi_is_smooth_across_series_switch():
    a = np.array([-1.0000001e-2, -0.99999e-2, 0.99999e-2, 1.0000001e-2, 1e-9, -1e-9])
    assert np.allclose(el.log1p_ratio(a), np.log1p(a) / a, rtol=1e-13)


def test_dropper_slack_and_stiffness_fd():
    rng = np.random.default_rng(4)
    l = rng.normal(size=(10, 3))
    L = np.linalg.norm(l, axis=1)
    l0 = L * rng.uniform(0.9, 1.1, 10)
    k = np.full(10, 2e5)
    t = el.dropper_tension(l, l0, k)
    assert np.all(t[L <= l0] == 0.0) and np.all(t[L > l0] > 0.0)
    assert np.allclose(el.dropper_tension(l, l0, k, bilateral=True), k * (L - l0))
    K, Kl = el.dropper_stiffness(l, l0, k)
    force = lambda l, l0: (el.dropper_tension(l, l0, k) / np.linalg.norm(l, axis=1))[:, None] * l
    for i in range(3):
        d = np.zeros_like(l)
        d[:, i] = 1e-7
        fd = (force(l + d, l0) - force(l - d, l0)) / 2e-7
        assert np.abs(fd - K[:, :, i]).max() / 2e5 < 1e-6
    fd = (force(l, l0 + 1e-7) - force(l, l0 - 1e-7)) / 2e-7
    assert np.abs(fd - Kl).max() / 2e5 < 1e-6


def _kernel_law(dtype, f, l0, l, dv, beta):
    """The Warp kernels' cable law (kernels/ocl.py `flexibility`, `cable_damping`) on the CPU."""
    import warp as wp

    from oclwarp.kernels import ocl

    k = ocl.make(dtype)
    vec3, flex_t, flexibility, cable_damping = k["vec3"], k["flex_t"], k["flexibility"], k["cable_damping"]

    @wp.kernel(module="unique")
    def probe(f: wp.array(dtype=vec3), l0: wp.array(dtype=dtype), l: wp.array(dtype=vec3), dv: wp.array(dtype=vec3),
              beta: dtype, c: wp.array(dtype=flex_t), fd: wp.array(dtype=vec3)):
        e = wp.tid()
        c[e] = flexibility(f[e], l0[e], dtype(EA), dtype(W))
        fd[e] = cable_damping(c[e], l[e], dv[e], beta, 0)

    arr = lambda x, t: wp.array(x, dtype=t, device="cpu")
    c = wp.zeros(len(l0), dtype=flex_t, device="cpu")
    fd = wp.zeros(len(l0), dtype=vec3, device="cpu")
    wp.launch(probe, dim=len(l0), device="cpu",
              inputs=[arr(f, vec3), arr(l0, dtype), arr(l, vec3), arr(dv, vec3), dtype(beta), c, fd])
    c = c.numpy().astype(float)
    K = c[:, [[3, 6, 7], [6, 4, 8], [7, 8, 5]]]
    return c[:, :3], K, fd.numpy().astype(float)


@pytest.mark.parametrize("precision,tol", [(64, 1e-11), (32, 1e-4)])
def test_kernel_law_equals_the_host_law(precision, tol):
    """The kernels evaluate the catenary law with its denominators inverted once; it must equal
    the host law (chord and stiffness K = F^-1), on both sides of the series switch and for steep
    end forces (f3 > 0, f6 < 0), and the transverse damping must be beta P K P dv. K's error is
    relative to its condition: the inversion of F in either law loses that much."""
    import warp as wp

    f, l0 = _random_cables(40, seed=5)
    f[:5, 2] = 3.0 * np.abs(f[:5, 0])  # steep at I: f3 > 0 large
    f[5:10, 2] = W * l0[5:10] + 3.0 * np.abs(f[5:10, 0])  # steep at J: f6 < 0
    f[10:15, :2] *= 1e-3  # slack: a = s c / (Ti - f3) well above the series switch
    t = el._cable_terms(f, l0, W)
    a = t.s * (1 + (t.s - 2 * t.f3) / t.S) / t.Ti_m
    assert (np.abs(a) >= 1e-2).any() and (np.abs(a) < 1e-2).any()  # both branches of ln(1 + a)/a
    l = el.cable_lengths(f, l0, EA, W)
    dv = np.random.default_rng(6).normal(size=f.shape)
    beta = 1e-4
    lk, K, fd = _kernel_law(wp.float64 if precision == 64 else wp.float32, f, l0, l, dv, beta)
    F = el.cable_flexibility(f, l0, EA, W)[0]
    K_host = np.linalg.inv(F)
    scale = np.abs(K_host).max(axis=(1, 2)) * np.linalg.cond(F)
    assert (np.abs(lk - l).max(axis=1) / np.abs(l).max(axis=1)).max() < tol
    assert (np.abs(K - K_host).max(axis=(1, 2)) / scale).max() < tol
    n = l / np.linalg.norm(l, axis=1)[:, None]
    P = np.eye(3) - n[:, :, None] * n[:, None, :]
    fd_host = beta * np.einsum("eij,ejk,ekl,el->ei", P, K_host, P, dv)
    assert (np.abs(fd - fd_host).max(axis=1) / (beta * scale * np.abs(dv).max(axis=1))).max() < tol


def test_cable_step_converges_and_keeps_the_flexibility_only_where_asked():
    """kernels/ocl.py `cable_step`: the warm-started Newton corrections converge quadratically on
    the chord (each correction's error, relative to the force, within 1e3 times the square of the
    one before);
    keep_flex changes no force, bit for bit, and only decides the flexibility returned: at the new
    end force where the kernel carries it (keep_flex 1), else the one before the last correction,
    which the caller drops (with one correction: the warm start's, as given)."""
    import warp as wp

    from oclwarp.kernels import ocl

    k = ocl.make(wp.float64)
    vec3, flex_t, flexibility, cable_step = k["vec3"], k["flex_t"], k["flexibility"], k["cable_step"]

    @wp.kernel(module="unique")
    def probe(f0: wp.array(dtype=vec3), l0: wp.array(dtype=wp.float64), l: wp.array(dtype=vec3), iters: int,
              keep: int, f: wp.array(dtype=vec3), fd: wp.array(dtype=vec3), c: wp.array(dtype=flex_t),
              c_new: wp.array(dtype=flex_t), c_warm: wp.array(dtype=flex_t)):
        e = wp.tid()
        cw = flexibility(f0[e], l0[e], wp.float64(EA), wp.float64(W))
        fe, ce, fde = cable_step(f0[e], cw, l[e], vec3(wp.float64(0.1), wp.float64(-0.2), wp.float64(0.05)), l0[e],
                                 wp.float64(EA), wp.float64(W), wp.float64(1e-4), iters, 0, keep)
        f[e] = fe
        fd[e] = fde
        c[e] = ce
        c_new[e] = flexibility(fe, l0[e], wp.float64(EA), wp.float64(W))
        c_warm[e] = cw

    f_true, l0 = _random_cables(30, seed=11)
    l = el.cable_lengths(f_true, l0, EA, W)
    f0 = f_true * (1.0 + 1e-3 * np.random.default_rng(12).normal(size=f_true.shape))  # last step's end force
    arr = lambda x, t: wp.array(x, dtype=t, device="cpu")
    got = {}
    for iters in (1, 2):
        for keep in (0, 1):
            out = [wp.zeros(len(l0), dtype=t, device="cpu") for t in (vec3, vec3, flex_t, flex_t, flex_t)]
            wp.launch(probe, dim=len(l0), device="cpu",
                      inputs=[arr(f0, vec3), arr(l0, wp.float64), arr(l, vec3), iters, keep, *out])
            got[iters, keep] = [o.numpy() for o in out]
    T = np.linalg.norm(f_true, axis=1)
    err = [np.linalg.norm(f0 - f_true, axis=1) / T] + [np.linalg.norm(got[i, 1][0] - f_true, axis=1) / T
                                                        for i in (1, 2)]
    # the roundoff floor: the chord known to 1e-16 of itself, the force through K = EA / l0 at most
    assert err[0].min() > 1e-4 and (err[1] < 0.5 * err[0]).all()
    assert (err[2] < 1e3 * err[1] ** 2 + 1e-10).all() and np.median(err[2]) < 1e-3 * np.median(err[1])
    for iters in (1, 2):
        f_kept, fd_kept, c_kept, c_new, _ = got[iters, 1]
        f_drop, fd_drop, c_drop, _, c_warm = got[iters, 0]
        assert np.array_equal(f_kept, f_drop) and np.array_equal(fd_kept, fd_drop)
        assert np.array_equal(c_kept, c_new)
        assert not np.array_equal(c_drop, c_new)
    assert np.array_equal(got[1, 0][2], got[1, 0][4])  # one correction, not kept: the warm start's
    assert np.array_equal(got[2, 0][2], got[1, 1][3])  # two: the flexibility after the first
