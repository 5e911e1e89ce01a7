"""Which line explains this trace: dropper defects identified from a contact-force trace.

The design line is simulated by the batch engine, and so is every candidate line; the search is
a sequence of batches, each shared by every trace being identified (`identify_many`):

A. speed: the healthy line at a grid of speeds around the reported one (and one set force
   higher); the speed whose force fits the trace best, to a parabola's minimum.
B. probes: at that speed, the healthy line, its speed and set-force sensitivities, and every
   candidate dropper (those in the searched section) lowered and raised by `probe_dz_mm`. Each
   dropper's effect is interpolated as a quadratic in dz through its three lines (slack droppers
   make it far from linear), and the dz that best explains the trace is found on a fine grid,
   with speed and set force as linear nuisance parameters.
C. refine, round by round: the best `candidates_refined` droppers simulated at their dz and
   `refine_step_mm` either side, with the defects already accepted in the line; the best of them
   (a parabola through its three misfits) is accepted where it lowers chi-square by more than
   `threshold`, and the next round looks for one more on what remains. A round whose best
   candidate the quadratic model does not give PRESCREEN of the threshold simulates nothing.

The comparison: both forces on one 0.1 m grid of position, low-passed at 20 Hz of the reported
speed (so both filters are the same in space), over the searched section and one dropper
interval before it. chi-square weighs each grid sample by the independent samples it stands for
(2 * cutoff / speed per metre) and divides by the noise of the band: the trace's own
high-frequency excess over the healthy line's, carried into the band as white noise is, plus a
model-error floor `model_error_N`. Positions are taken as exact (an inspection train registers
them at the masts); the speed is not taken from t_s where the trace reports one, since a trace
sampled on distance carries a rebuilt time axis. Units: SI (m, N, s); dz in m.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .analysis import central_section, lowpass
from .errors import OptionError, check_speed
from .model import Defect, Model
from .prepare import Preparation
from .results import END_MARGIN_M, Scenario, defect_key

__all__ = ["IdentifyOptions", "FoundDefect", "Identification", "identify", "identify_many"]


def _field(default, lo, hi, doc):
    return field(default=default, metadata={"range": (lo, hi), "doc": doc})


@dataclass(frozen=True)
class IdentifyOptions:
    """The search's knobs (SI). threshold and model_error_N were set on the tuning set of
    scripts/evaluate_identify.py, which is kept apart from the reported set."""

    speed_span: float = _field(0.03, 0.0, 0.2, "reported speed's uncertainty searched, +- fraction")
    speed_step: float = _field(0.01, 0.001, 0.05, "speed grid step, fraction of the reported speed")
    probe_dz_m: float = _field(0.004, 0.0005, 0.02, "dz of the probe lines, m")
    dz_max_m: float = _field(0.012, 0.001, 0.1, "largest |dz| searched, m")
    candidates_refined: int = _field(3, 1, 50, "droppers refined by simulation each round")
    refine_step_m: float = _field(0.001, 0.0001, 0.005, "dz either side of a refined estimate, m")
    max_defects: int = _field(3, 0, 20, "defects looked for in one section")
    threshold: float = _field(25.0, 0.0, 1e6, "chi-square drop that accepts a defect")
    model_error_N: float = _field(0.5, 0.0, 100.0, "model-error floor of the band, N rms")
    grid_m: float = _field(0.1, 0.01, 1.0, "position grid of the comparison, m")
    cutoff_hz: float = _field(20.0, 1.0, 200.0, "low-pass of the comparison, Hz at the reported speed")
    speed_probe: float = _field(0.005, 0.0005, 0.05, "speed step of the speed sensitivity, fraction")
    force_probe: float = _field(0.05, 0.001, 0.5, "set-force step of the force sensitivity, fraction")

    def check(self) -> None:
        for f in self.__dataclass_fields__.values():
            lo, hi = f.metadata["range"]
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and lo <= v <= hi):
                raise OptionError(f"identify option {f.name} = {v!r} is out of range: allowed {lo:g} .. {hi:g} "
                                 f"({f.metadata['doc']})", field=f.name)


@dataclass(frozen=True)
class FoundDefect:
    span: int
    dropper: int
    x_m: float
    dz_m: float
    dz_sigma_m: float
    chi2_drop: float  # how much better the line with it explains the trace

    def report(self) -> dict:
        return {"span": self.span, "dropper": self.dropper, "x_m": round(self.x_m, 3),
                "dz_mm": round(1e3 * self.dz_m, 3), "dz_sigma_mm": round(1e3 * self.dz_sigma_m, 3),
                "chi2_drop": round(self.chi2_drop, 2)}


@dataclass
class Identification:
    """The answer for one trace, and what it stands on."""

    defects: list  # of FoundDefect, in the order found
    speed_m_s: float  # estimated
    reported_speed_m_s: float
    set_force_N: float  # estimated
    noise_N: float  # raw-rate noise rms estimated from the trace
    band_sigma_N: float  # the band's noise rms used in chi-square (noise + model-error floor)
    chi2_healthy: float
    chi2_final: float
    samples: float  # independent samples in the comparison window
    candidates: list  # round 1: dicts span, dropper, x_m, dz_m, chi2 (the quadratic model's), ranked
    section_m: tuple
    x_m: np.ndarray  # comparison grid
    measured_N: np.ndarray  # the trace's band
    healthy_N: np.ndarray  # the design line's band at the estimated speed and force
    fitted_N: np.ndarray  # the identified line's band
    lines_simulated: int = 0
    wall_s: float = 0.0

    def report(self) -> dict:
        """The `oclwarp identify --json` payload (mm and km/h named in the keys)."""
        return {"defects": [d.report() for d in self.defects],
                "speed_kmh": round(3.6 * self.speed_m_s, 3), "reported_speed_kmh": round(3.6 * self.reported_speed_m_s, 3),
                "set_force_N": round(self.set_force_N, 3), "noise_N": round(self.noise_N, 3),
                "band_sigma_N": round(self.band_sigma_N, 3), "chi2_healthy": round(self.chi2_healthy, 2),
                "chi2_final": round(self.chi2_final, 2), "independent_samples": round(self.samples, 1),
                "section_m": list(self.section_m),
                "candidates": [{"span": c["span"], "dropper": c["dropper"], "x_m": round(c["x_m"], 3),
                                "dz_mm": round(1e3 * c["dz_m"], 3), "chi2": round(c["chi2"], 2)}
                               for c in self.candidates],
                "lines_simulated": self.lines_simulated, "wall_s": round(self.wall_s, 3)}


class _Lines:
    """Contact force of candidate lines (speed, set force, defects), each distinct one simulated
    once; shapes and starts from one `prepare.Preparation` (the healthy line first, the others
    as its corrections); infeasible lines found before a batch."""

    def __init__(self, model: Model, section, device, precision, workers, engine):
        self.model, self.section, self.device, self.precision = model, section, device, precision
        self.engine = engine
        self.prep = Preparation(model, workers=workers)
        self.runs = {}
        self.simulated = 0

    def shapes_of(self, defect_sets) -> list:
        """The TCUD shape of each line, None where it cannot be built (a dropper would push)."""
        _ = self.prep.healthy
        return [p.shape for p in self.prep.lines(defect_sets)]

    def simulate(self, keys) -> None:
        from .simulate import simulate  # the engine only when lines are simulated

        todo = [k for k in dict.fromkeys(keys) if k not in self.runs]
        for lo in range(0, len(todo), 4096):
            part = todo[lo:lo + 4096]
            res = simulate(self.model, [Scenario(v, d, f) for v, f, d in part], device=self.device,
                           precision=self.precision, section_m=self.section, preparation=self.prep,
                           engine=self.engine)
            for k, run in zip(part, res.runs):
                self.runs[k] = run
            self.simulated += len(part)


# the estimated speed is rounded to this before lines are simulated there, so that traces of one
# speed share their lines (the answer of a trace does not depend on which others are identified
# with it); the speed column takes up the rest
SPEED_QUANTUM_M_S = 0.25 / 3.6
# a round simulates its candidates only where the quadratic model's best lowers chi-square by
# at least this share of the threshold (a cheap screen: a real defect's drop is far above it)
PRESCREEN = 0.25


def _snap(value, quantum):
    return np.round(np.asarray(value, float) / quantum) * quantum


SPEED_AGREEMENT = 0.05  # a reported speed and the trace's x over t may differ by this fraction


def _check_line(trace, model: Model) -> None:
    """The trace must be of the model's line: on it, and of its spans, droppers and supports
    where the trace carries them."""
    c = model.catenary
    x0, x1 = float(trace.x_m[0]), float(trace.x_m[-1])
    if x0 < -c.anchor_offset_m or x1 > c.length_m + c.anchor_offset_m:
        raise OptionError(f"the trace runs {x0:.1f} .. {x1:.1f} m, off the model's line (0 .. {c.length_m:g} m, "
                          f"{c.spans} spans): give the model of the trace's line", field="model")
    geo = trace.geometry
    if geo is not None and not (math.isclose(geo.span_m, c.span_length_m, rel_tol=1e-6)
                                and math.isclose(geo.dropper_interval_m, c.dropper_interval_m, rel_tol=1e-6)):
        raise OptionError(f"the trace's line has spans of {geo.span_m:g} m and droppers {geo.dropper_interval_m:g} m "
                          f"apart, the model's {c.span_length_m:g} m and {c.dropper_interval_m:g} m: give the model "
                          f"of the trace's line", field="model")
    supports = trace.support_x_m
    if supports is not None:
        mine = np.array([c.support_x(s) for s in range(c.spans + 1)])
        if len(supports) != len(mine) or not np.allclose(supports, mine, atol=1e-6):
            raise OptionError(f"the trace's line has {len(supports)} supports ({supports[0]:g} .. {supports[-1]:g} m), "
                              f"the model's {len(mine)} (0 .. {mine[-1]:g} m): give the model of the trace's line",
                              field="model")


def _key(speed, force, defects=()):
    """A line's cache key: speed and set force to 1e-9, dz to 1e-3 mm (so that equal requests of
    different traces share one simulation)."""
    return (round(float(speed), 9), round(float(force), 9),
            defect_key(Defect(d.span, d.dropper, round(d.dz_m, 6)) for d in defects))


class _Band:
    """A force on the comparison grid, low-passed in space, over the window."""

    def __init__(self, x_lo, x_hi, window, grid_m, cutoff_per_m):
        self.x = np.arange(x_lo, x_hi, grid_m)
        self.grid_m, self.cutoff_per_m = grid_m, cutoff_per_m
        self.inside = (self.x >= window[0]) & (self.x <= window[1])

    def __call__(self, x, force):
        if not np.all(np.isfinite(force)):
            return None
        f = lowpass(np.interp(self.x, x, force), 1.0 / self.grid_m, self.cutoff_per_m)
        return f[self.inside]

    def white_gain(self, x, seed=0) -> float:
        """Variance of unit white noise at the trace's samples, once in the band."""
        noise = np.random.default_rng(seed).standard_normal(len(x))
        return float(np.var(self(x, noise)))


NOISE_CUTOFF_HZ = 50.0  # the noise is judged above this, where the line's own force is weak


def _noise_rms(trace, healthy_run, window) -> float:
    """The trace's white-noise rms at its own rate: the median absolute deviation of its residual
    against the healthy line above NOISE_CUTOFF_HZ (robust to a defect's local residual), scaled
    by the share of white noise that the same high-pass lets through."""
    x, rate = trace.x_m, trace.rate_hz
    sel = (x >= window[0]) & (x <= window[1])
    hp = lambda f: (f - lowpass(f, rate, NOISE_CUTOFF_HZ))[sel]  # noqa: E731
    r = hp(trace.force_N - np.interp(x, healthy_run.x_m, healthy_run.contact_force_N))
    gain = np.var(hp(np.random.default_rng(0).standard_normal(len(x))))
    return float(1.4826 * np.median(np.abs(r - np.median(r))) / math.sqrt(gain))


def _parabola_min(z, m):
    """Minimum of the parabola through three (z, misfit) points: (z*, m*, curvature a) with
    m = a (z - z*)^2 + m*; the best point where it opens downwards or its minimum lies outside."""
    z, m = np.asarray(z, float), np.asarray(m, float)
    i = int(np.argmin(m))
    if len(z) == 3 and np.all(np.isfinite(m)):
        a, b, c = np.polyfit(z, m, 2)
        if a > 0:
            zs = -b / (2 * a)
            if z.min() <= zs <= z.max():
                return float(zs), float(c - b * b / (4 * a)), float(a)
    return float(z[i]), float(m[i]), float("nan")


def _bracketed_min(pts):
    """(z*, chi*, curvature, the three points used) of (dz, chi2, key) points sorted by dz: the
    parabola through the best and its neighbours where it brackets the minimum."""
    i = int(np.argmin([c for _, c, _ in pts]))
    near = pts[max(0, i - 1):i + 2]
    z, c, a = _parabola_min([q[0] for q in near], [q[1] for q in near])
    return z, c, a, near


def _extend(pts, lo, hi, step):
    """The next dz to simulate where the best point lies at an end of the points (not bracketed),
    None where it is bracketed or the end is the feasible range's."""
    i = int(np.argmin([c for _, c, _ in pts]))
    if 0 < i < len(pts) - 1:
        return None
    z = pts[i][0] + (step if i == len(pts) - 1 else -step)
    return z if lo <= z <= hi and all(abs(z - q[0]) > 1e-6 for q in pts) else None


@dataclass
class _Probe:
    """A candidate dropper's quadratic model in dz, from its lines at z_lo < 0 < z_hi."""

    span: int
    dropper: int
    x_m: float
    z_lo: float
    z_hi: float
    dz_min: float  # feasible below this no longer (the dropper would push)


class _Target:
    """One trace's identification, a generator of batches (see the module's stages)."""

    def __init__(self, trace, model: Model, lines: _Lines, opts: IdentifyOptions, section, reported_speed):
        c = model.catenary
        self.trace, self.model, self.lines, self.o = trace, model, lines, opts
        self.section = section
        self.v_rep = reported_speed
        interval = c.dropper_interval_m
        self.window = (section[0] - interval, section[1])
        x = trace.x_m
        lo, hi = max(x[0], self.window[0] - 3 * interval), min(x[-1], section[1] + END_MARGIN_M - 1.0)
        if not (lo <= self.window[0] - 5.0 and hi >= self.window[1] + 5.0):
            raise OptionError(f"the trace covers {x[0]:.1f} .. {x[-1]:.1f} m; identifying defects in "
                             f"{section[0]:g} .. {section[1]:g} m needs {self.window[0] - 5.0:.1f} .. "
                             f"{self.window[1] + 5.0:.1f} m")
        self.band = _Band(lo, hi, self.window, opts.grid_m, opts.cutoff_hz / reported_speed)
        self.measured = self.band(x, trace.force_N)
        self.weight = opts.grid_m * 2.0 * opts.cutoff_hz / reported_speed  # independent samples per grid sample
        self.gain = self.band.white_gain(x)
        self.candidates = [(s, d, c.dropper_x(s, d)) for s in range(1, c.spans + 1)
                           for d in range(1, len(c.dropper_positions_m) + 1)
                           if section[0] <= c.dropper_x(s, d) <= section[1]]

    def law(self, v):
        return self.model.pantograph.set_force_N(v)

    def bands(self, keys):
        return [self.band(self.lines.runs[k].x_m, self.lines.runs[k].contact_force_N) for k in keys]

    def misfit(self, r, N):
        """||P r||^2 with P projecting out the nuisance columns N (k, n)."""
        if r is None:
            return math.inf
        coef, *_ = np.linalg.lstsq(N.T, r, rcond=None)
        e = r - N.T @ coef
        return float(e @ e)

    def steps(self):
        o = self.o
        t0 = time.perf_counter()
        # A: speed
        ps = np.arange(-o.speed_span, o.speed_span + 1e-12, o.speed_step) if o.speed_span > 0 else np.zeros(1)
        vs = _snap(self.v_rep * (1.0 + ps), SPEED_QUANTUM_M_S)
        i0 = int(np.argmin(np.abs(ps)))
        kA = [_key(v, self.law(v)) for v in vs]
        kF = _key(vs[i0], self.law(vs[i0]) * (1 + o.force_probe))
        yield kA + [kF]
        bA = self.bands(kA)
        SF = (self.bands([kF])[0] - bA[i0]) / (self.law(vs[i0]) * o.force_probe)
        fits = []
        for b in bA:
            r = self.measured - b
            a = float(r @ SF / (SF @ SF))
            fits.append(float(np.sum((r - a * SF) ** 2)))
        m = np.array(fits)
        i = int(np.clip(np.argmin(m), 1, len(m) - 2)) if len(m) >= 3 else int(np.argmin(m))
        p_star = _parabola_min(ps[i - 1:i + 2], m[i - 1:i + 2])[0] if len(m) >= 3 else float(ps[i])
        # the lines from here on run at the set-force law of the estimated speed; the set force
        # itself is a linear nuisance (the force column), so traces of one speed share them
        v = float(_snap(self.v_rep * (1.0 + p_star), SPEED_QUANTUM_M_S))
        f_set = self.law(v)

        # B: probes at the estimated speed and force
        probes = self._probes()
        k0 = _key(v, f_set)
        kv = [_key(v * (1 + s * o.speed_probe), f_set) for s in (-1, 1)]
        kf = _key(v, f_set * (1 + o.force_probe))
        kp = [(_key(v, f_set, (Defect(p.span, p.dropper, p.z_lo),)), _key(v, f_set, (Defect(p.span, p.dropper, p.z_hi),)))
              for p in probes]
        yield [k0, *kv, kf, *[k for pair in kp for k in pair]]
        b0 = self.bands([k0])[0]
        bv = self.bands(kv)
        N = np.stack([(bv[1] - bv[0]) / (2 * v * o.speed_probe),
                      (self.bands([kf])[0] - b0) / (f_set * o.force_probe)])
        self.N = N
        self.noise = _noise_rms(self.trace, self.lines.runs[k0], self.window)
        self.sigma2 = self.noise ** 2 * self.gain + o.model_error_N ** 2
        models = []
        for p, (klo, khi) in zip(probes, kp):
            blo, bhi = self.bands([klo, khi])
            if blo is None or bhi is None:
                continue
            # Lagrange quadratic through (z_lo, blo), (0, b0), (z_hi, bhi): g(z) - b0 = a z + c z^2
            dlo, dhi = blo - b0, bhi - b0
            cq = (dhi / p.z_hi - dlo / p.z_lo) / (p.z_hi - p.z_lo)
            aq = dhi / p.z_hi - cq * p.z_hi
            models.append((p, aq, cq))
        self.models = models
        chi2_h = self.chi2(self.misfit(self.measured - b0, N))
        ranked = self._rank(self.measured - b0, models, exclude=())
        self.ranked0 = ranked

        # C: rounds of refinement, each one batch (and a few more while the best is not bracketed)
        accepted = []  # (probe, z*, sigma, chi2 drop)
        base_key, base_chi2, base_band = k0, chi2_h, b0
        ranked = self.ranked0
        while len(accepted) < o.max_defects and ranked:
            if base_chi2 - ranked[0][2] < PRESCREEN * o.threshold:
                break  # not even the quadratic model's best comes near the threshold: nothing to simulate
            prior = tuple(Defect(q.span, q.dropper, qz) for q, qz, *_ in accepted)
            trials = [(p, self._points(p, [z - o.refine_step_m, z, z + o.refine_step_m], prior, v, f_set))
                      for p, z, _ in ranked[:o.candidates_refined]]
            trials = [(p, pts) for p, pts in trials if pts]
            if not trials:
                break
            yield [base_key] + [k for _, pts in trials for _, k in pts]
            if accepted:  # the line with the accepted defects, simulated as it is
                base_chi2 = self._scored([(0.0, base_key)])[0][1]
            scored = [(p, self._scored(pts)) for p, pts in trials]
            p, pts = min(scored, key=lambda t: min(c for _, c, _ in t[1]))
            for _ in range(4):  # bracket the best one's minimum
                more = _extend(pts, p.dz_min, o.dz_max_m, o.refine_step_m)
                if more is None:
                    break
                new = self._points(p, [more], prior, v, f_set)
                if not new:
                    break
                yield [k for _, k in new]
                pts = sorted(pts + self._scored(new))
            z_star, chi_star, a, near = _bracketed_min(pts)
            drop = base_chi2 - chi_star
            if not drop > o.threshold:
                break
            dof = max(1.0, self.samples - 2 - 2 * (len(accepted) + 1))
            inflate = math.sqrt(max(1.0, chi_star / dof))
            sigma = (1.0 / math.sqrt(a) if a > 0 else o.refine_step_m) * inflate
            accepted.append((p, round(z_star, 6), sigma, drop))
            # the next round ranks on the trace minus this line, interpolated from the refined
            # lines (its own simulation comes with the next batch)
            base_band = _interp_bands([z for z, _, _ in near], self.bands([k for _, _, k in near]), z_star)
            base_key = _key(v, f_set, prior + (Defect(p.span, p.dropper, round(z_star, 6)),))
            base_chi2 = chi_star
            ranked = self._rank(self.measured - base_band, self.models, exclude={(q.span, q.dropper) for q, *_ in accepted})
        if accepted:  # the identified line simulated as it is, for the final chi-square and picture
            yield [base_key]
            base_band = self.bands([base_key])[0]
            base_chi2 = self.chi2(self.misfit(self.measured - base_band, N) if base_band is not None else math.inf)
        coef, *_ = np.linalg.lstsq(N.T, self.measured - base_band, rcond=None)
        found = [FoundDefect(p.span, p.dropper, p.x_m, z, s, d) for p, z, s, d in accepted]
        cands = [{"span": p.span, "dropper": p.dropper, "x_m": p.x_m, "dz_m": z, "chi2": chi} for p, z, chi in self.ranked0]
        return Identification(
            defects=found, speed_m_s=float(v + coef[0]), reported_speed_m_s=self.v_rep,
            set_force_N=float(f_set + coef[1]), noise_N=self.noise, band_sigma_N=math.sqrt(self.sigma2),
            chi2_healthy=chi2_h, chi2_final=base_chi2, samples=self.samples, candidates=cands,
            section_m=tuple(self.section), x_m=self.band.x[self.band.inside], measured_N=self.measured,
            healthy_N=b0, fitted_N=base_band, wall_s=time.perf_counter() - t0)

    def _points(self, p, zs, prior, v, f_set):
        """(dz, key) of the feasible lines with dropper p at each dz (clipped to its range)."""
        qs = sorted(set(round(float(np.clip(z, p.dz_min, self.o.dz_max_m)), 6) for z in zs))
        qs = [q for q in qs if abs(q) >= 1e-5]
        sets = [prior + (Defect(p.span, p.dropper, q),) for q in qs]
        return [(q, _key(v, f_set, ds)) for q, ds, sh in zip(qs, sets, self.lines.shapes_of(sets)) if sh is not None]

    def _scored(self, pts):
        """(dz, chi2, key) of simulated lines."""
        bands = self.bands([k for _, k in pts])
        return [(z, self.chi2(self.misfit(None if b is None else self.measured - b, self.N)), k)
                for (z, k), b in zip(pts, bands)]

    @property
    def samples(self) -> float:
        return self.weight * len(self.measured)

    def chi2(self, misfit):
        return misfit * self.weight / self.sigma2

    def _rank(self, r, models, exclude):
        """(probe, dz, chi2) of every candidate, the quadratic model's best dz on a 0.1 mm grid,
        speed and force projected out; best first."""
        o = self.o
        N = self.N
        Q, _ = np.linalg.qr(N.T)
        proj = lambda u: u - Q @ (Q.T @ u)  # noqa: E731
        rp = proj(r)
        out = []
        for p, aq, cq in models:
            if (p.span, p.dropper) in exclude:
                continue
            ap, cp = proj(aq), proj(cq)
            z = np.arange(p.dz_min, o.dz_max_m + 1e-12, 1e-4)
            rr, ra, rc, aa, ac, cc = rp @ rp, rp @ ap, rp @ cp, ap @ ap, ap @ cp, cp @ cp
            m = rr - 2 * z * ra - 2 * z ** 2 * rc + z ** 2 * aa + 2 * z ** 3 * ac + z ** 4 * cc
            j = int(np.argmin(m))
            out.append((p, round(float(z[j]), 6), self.chi2(float(m[j]))))
        out.sort(key=lambda t: t[2])
        return out

    def _probes(self) -> list:
        """Every candidate's probe lines; the lower probe kept feasible (a lowered dropper loses
        tension about linearly with dz, and past zero it would have to push)."""
        o, lines = self.o, self.lines
        healthy = lines.shapes_of([()])[0]
        his = lines.shapes_of([(Defect(s, d, o.probe_dz_m),) for s, d, _ in self.candidates])
        out = []
        for (s, d, x), hi in zip(self.candidates, his):
            if hi is None:
                continue
            e = lines.prep.mesh.dropper_element(s, d)
            t0, t1 = healthy.dropper_tension[e], hi.dropper_tension[e]
            slope = (t1 - t0) / o.probe_dz_m
            # just short of where the line says it goes slack; a point past the true limit is
            # found infeasible by its TCUD and left out
            dz_min = max(-o.dz_max_m, 0.98 * (-t0 / slope if slope > 0 else -o.dz_max_m))
            out.append(_Probe(s, d, x, round(max(-o.probe_dz_m, 0.8 * dz_min), 6), o.probe_dz_m, dz_min))
        los = lines.shapes_of([(Defect(p.span, p.dropper, p.z_lo),) for p in out])
        return [p for p, lo in zip(out, los) if lo is not None]


def _interp_bands(zs, bands, z):
    """The band at z, interpolated (quadratically where three lines are there) between lines."""
    if any(b is None for b in bands):
        return bands[int(np.argmin(np.abs(np.asarray(zs) - z)))]
    if len(zs) == 1:
        return bands[0]
    w = np.polyfit(zs, np.stack(bands), min(2, len(zs) - 1))  # (degree + 1, grid)
    return sum(c * z ** (len(w) - 1 - i) for i, c in enumerate(w))


def identify_many(traces, model: Model, *, section_m=None, speeds_m_s=None, options: IdentifyOptions | None = None,
                  device: str | None = None, precision: int = 64, workers: int | None = None,
                  engine=None) -> list:
    """Identify the defects behind each trace (`analysis.trace.Trace`) on the line `model`; one
    batch of the engine per stage serves every trace. section_m: the searched section (default:
    the trace's own, else the model's central one); speeds_m_s: the reported speed of each trace
    (default: the trace's `speed_m_s`)."""
    o = IdentifyOptions() if options is None else options
    o.check()
    traces = list(traces)
    if not traces:
        raise OptionError("no traces: give at least one")
    if model.trailing_pantographs:
        raise OptionError(f"the model's train has {len(model.train)} pantographs: identification takes the trace of a "
                         f"line run by one pantograph (an inspection train's raised one); give a model without "
                         f"trailing_pantographs")
    c = model.catenary
    sections = []
    for tr in traces:
        sec = tuple(section_m) if section_m is not None else (tr.section_m or central_section(c.spans, c.span_length_m))
        if not (0.0 <= sec[0] < sec[1] <= c.length_m):
            raise OptionError(f"section_m {sec} is out of range: allowed 0 <= x0 < x1 <= {c.length_m:g} m",
                              field="section_m")
        if not tr.rate_hz >= 4 * NOISE_CUTOFF_HZ:
            raise OptionError(f"the trace's sample rate {tr.rate_hz:g} Hz is out of range: allowed >= "
                             f"{4 * NOISE_CUTOFF_HZ:g} Hz (its noise is judged above {NOISE_CUTOFF_HZ:g} Hz)")
        if not np.all(np.diff(tr.x_m) > 0):
            raise OptionError("the trace's x_m must increase from sample to sample (a run at constant speed)")
        _check_line(tr, model)
        sections.append(sec)
    speeds = [tr.speed_m_s for tr in traces] if speeds_m_s is None else list(speeds_m_s)
    for tr, v in zip(traces, speeds):
        check_speed(v)
        own = float((tr.x_m[-1] - tr.x_m[0]) / (tr.t_s[-1] - tr.t_s[0]))
        if abs(own - v) > SPEED_AGREEMENT * v:
            raise OptionError(f"speed {3.6 * v:g} km/h is far from the trace's own x over t ({3.6 * own:.4g} km/h): "
                              f"allowed within {100 * SPEED_AGREEMENT:g} %", field="speed_m_s")
    if len(set(sections)) != 1:
        raise OptionError("traces identified together must share one section (give section_m)")
    lines = _Lines(model, sections[0], device, precision, workers, engine)
    targets = [_Target(tr, model, lines, o, sections[0], v) for tr, v in zip(traces, speeds)]
    t0 = time.perf_counter()
    gens = {i: t.steps() for i, t in enumerate(targets)}
    pending = {i: next(g) for i, g in gens.items()}
    results = [None] * len(targets)
    while pending:
        lines.simulate([k for keys in pending.values() for k in keys])
        nxt = {}
        for i, keys in pending.items():
            try:
                nxt[i] = gens[i].send(None)
            except StopIteration as stop:
                results[i] = stop.value
        pending = nxt
    wall = time.perf_counter() - t0
    for r in results:
        r.lines_simulated, r.wall_s = lines.simulated, wall
    return results


def identify(trace, model: Model, **kwargs) -> Identification:
    """The defects behind one trace (see `identify_many`)."""
    return identify_many([trace], model, **kwargs)[0]
