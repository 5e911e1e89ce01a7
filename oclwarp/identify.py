"""Which line explains this trace: dropper defects told apart from the line's own irregularity and
from the model's error.

The design line is simulated by the batch engine, and so is every line the search needs; the
search is a sequence of batches, each shared by every trace being identified (`identify_many`):

A. speed: the healthy line at a grid of speeds around the reported one (and one set force
   higher); the speed whose force fits the trace best, to a parabola's minimum.
B. probes, at that speed (rounded to PROBE_SPEED_QUANTUM_M_S, so that traces share them): the
   healthy line; its sensitivities to speed, set force, each of the pantograph's uncertain
   parameters (masses, stiffnesses, frame damping) and each wire's tension (contact wire,
   messenger: its own TCUD shape); and every dropper of the comparison window and
   one interval either side lowered and raised by `probe_dz_m`. Each dropper's effect on the
   force is a quadratic in its dz through its three lines (slack droppers make it far from
   linear), a straight line on beyond them.
C. the joint fit, without the engine: every probed dropper's dz at once, with the line's normal
   irregularity as their prior (a Gaussian line of `irregularity_std_m` and correlation
   `irregularity_corr_m`, plus `dropper_tolerance_m` at each dropper alone), the set force as a
   free nuisance, the speed about the reported one with a prior of `speed_prior`, the pantograph's
   parameters and the tensions as nuisances with priors of `pantograph_prior` and
   `tension_prior` (fractions): a wire's tension and the speed move the force alike (through the
   ratio of the speed to the wire's wave speed), and only the speed's prior tells them apart. A
   defect is a dropper whose dz departs from that prior: a free dz of its own on top of the
   irregularity. Defects are added one at a time (the one that lowers the objective most) while
   the drop exceeds `threshold`, each decision an F-test: the noise is judged from the residual
   of the fuller fit. A dropper the trace cannot see is never chosen: where a defect up to
   `dz_max_m` would not pass the threshold (`detectable_dz`, from its dz_sigma; the wire out of
   running over an overlap), a fitted "defect" is model error taken up by the fit's weakest
   direction, at a dz near the search's limit; such droppers are reported `unseen`.
D. refinement: the identified line (every dropper at its fitted dz, the speed, the pantograph and
   the tensions as fitted, rounded to SPEED_QUANTUM_M_S, PANTOGRAPH_QUANTUM and TENSION_QUANTUM)
   simulated as it is, and the fit of C repeated about it (linear in dz with a secant correction,
   the nuisances' columns about the line's own values), `refine_lines` times: a wire's tension
   moves the force far from linearly over its prior's +-3 %, which the columns of B alone leave
   as model error. Where the fit about the design leaves a band noise over `reprobe_ratio` times
   the white noise's (in variance: the model errs), the droppers that the first identified line
   moves are probed again about it (each its two lines, at its fitted dz less and more
   `probe_dz_m`) and their quadratics taken about their dz there: a dropper lowered towards
   slack, or a line whose irregularity has left some droppers carrying little, no longer acts as
   the design's quadratic says, and the secant's one direction a line does not mend that. Moved:
   a dz `reprobe_departure_m` or more off the design, or within a probe step of slack, and the
   neighbours of such a dropper; the others act as the design's quadratics say.

The noise of the comparison is the residual's own, in the band: its variance per grid sample and
its correlation length (the integrated autocorrelation, at least the band's own), so a model error
that is larger or more coloured than the white noise counts for what it is, with `model_error_N`
as its floor; the white noise estimated above 50 Hz only weighs the first fit. A reported defect's dz
is its departure from the irregularity the fit finds at its neighbours; dz_sigma comes from the
fit's curvature, with the prior's uncertainty of that irregularity in it.

The comparison: both forces on one 0.1 m grid of position, low-passed at 20 Hz of the reported
speed (so both filters are the same in space), over the searched section and one dropper
interval before it and half of one after it. Positions are taken as exact (an inspection train registers them at the
masts); the speed is not taken from t_s where the trace reports one, since a trace sampled on
distance carries a rebuilt time axis. Units: SI (m, N, s); dz in m.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_dist

from .analysis import central_section, lowpass
from .errors import OptionError, check_speed
from .irregularity import dropper_points
from .model import Defect, Model, Pantograph
from .pool import RunnerPool, host_workers
from .prepare import Preparation
from .results import END_MARGIN_M, Scenario, defect_key

__all__ = ["IdentifyOptions", "FoundDefect", "Identification", "identify", "identify_many", "identify_line",
           "inspection_sections", "suspects", "SUSPECT_COLUMNS", "PANTOGRAPH_NUISANCES", "TENSION_NUISANCES"]


def _mm_or_none(v_m: float):
    return round(1e3 * v_m, 3) if math.isfinite(v_m) else None


def _field(default, lo, hi, doc):
    return field(default=default, metadata={"range": (lo, hi), "doc": doc})


# the pantograph's parameters estimated as nuisances (those that are not zero in its data); the
# contact stiffness is a penalty of the model, the static force is the set force's column
PANTOGRAPH_NUISANCES = ("lower_frame_mass_kg", "upper_frame_mass_kg", "head_mass_kg",
                        "lower_frame_stiffness_N_per_m", "upper_frame_stiffness_N_per_m", "head_stiffness_N_per_m",
                        "lower_frame_damping_N_s_per_m", "upper_frame_damping_N_s_per_m", "head_damping_N_s_per_m")


MAX_PRIOR_M = 0.05  # the largest irregularity prior (a line so irregular has no design heights to speak of)

# the wires whose tension is estimated as a nuisance (a balance weight's tension is known to a few
# per cent: friction in its pulleys, the weight's own tolerance)
TENSION_NUISANCES = ("contact_wire", "messenger")


def tensioned(model: Model, wire: str, factor: float) -> Model:
    """The model with one wire's tension scaled by factor."""
    c = model.catenary
    w = getattr(c, wire)
    return dataclasses.replace(model, catenary=dataclasses.replace(
        c, **{wire: dataclasses.replace(w, tension_N=w.tension_N * factor)}))


# the refinement's lines run at the nuisances fitted so far, rounded to these (fractions) so that
# traces that fit alike share a line and each tension a preparation (a TCUD shape and a batch of
# its own); what is left is within the columns' nearly linear range: a wire's tension moves the
# force far from linearly over +-3 % (en50318: the -3 % change is not the +3 % one's negative),
# its shape over +-1 % and +-0.3 % correlated 0.85-0.93 with the 3 % one's
PANTOGRAPH_QUANTUM = 0.01
TENSION_QUANTUM = 0.01


@dataclass(frozen=True)
class IdentifyOptions:
    """The search's knobs (SI). The irregularity prior is an assumption about the line (a well-kept
    line's dropper heights, 1-2 mm rms); threshold is a chi-square quantile, not a fit to the
    evaluation sets of scripts/evaluate_identify.py."""

    speed_span: float = _field(0.03, 0.0, 0.2, "reported speed's uncertainty searched, +- fraction")
    # a wire's tension and the speed move the force alike (the ratio of the speed to the wire's wave
    # speed): the reported speed's own accuracy tells them apart
    speed_prior: float = _field(0.01, 0.0, 0.2, "uncertainty of the reported speed, fraction rms (0: free)")
    speed_step: float = _field(0.01, 0.001, 0.05, "speed grid step, fraction of the reported speed")
    probe_dz_m: float = _field(0.004, 0.0005, 0.02, "dz of the probe lines, m")
    dz_max_m: float = _field(0.012, 0.001, 0.1, "largest |dz| searched, m")
    max_defects: int = _field(3, 0, 20, "defects looked for in one section")
    # the largest of 9 healthy droppers' drops is the largest of 9 chi-square(1): 12 is about its 99 % point
    threshold: float = _field(12.0, 0.0, 1e6, "objective drop (chi-square units) that accepts a defect")
    irregularity_std_m: float = _field(0.0015, 0.0, MAX_PRIOR_M, "the line's normal height irregularity at the droppers, m rms")
    irregularity_corr_m: float = _field(20.0, 0.1, 1e4, "its correlation length along the line, m")
    dropper_tolerance_m: float = _field(0.0005, 1e-5, 0.05, "each dropper's own height error beside it, m rms")
    pantograph_prior: float = _field(0.1, 0.0, 0.5, "uncertainty of the pantograph's data, fraction rms (0: exact)")
    pantograph_probe: float = _field(0.1, 0.01, 0.5, "step of the pantograph's sensitivity lines, fraction")
    tension_prior: float = _field(0.03, 0.0, 0.2, "uncertainty of each wire's tension, fraction rms (0: exact)")
    tension_probe: float = _field(0.03, 0.005, 0.2, "step of the tension sensitivity lines, fraction")
    refine_lines: int = _field(3, 0, 6, "identified lines simulated, the fit repeated about each")
    # near slack a dropper's effect is not the design's quadratic; the probes again about the line
    # identified cost two lines a dropper, spent where the band's residual shows the model erring
    reprobe_ratio: float = _field(2.0, 0.0, 1e6, "the droppers probed again about the first identified line where "
                                  "the band's noise variance exceeds this many times the white noise's (0: always)")
    # a dropper near its design height (within its probes) and away from slack acts as the
    # design's quadratic says: probed again are those the line takes beyond that, and their
    # neighbours, whose effect a moved dropper changes most
    reprobe_departure_m: float = _field(0.002, 0.0, 0.1, "the droppers probed again: those whose identified dz is this "
                                        "far from the design or within a probe step of slack, and their neighbours "
                                        "(0: every fitted dropper)")
    model_error_N: float = _field(0.5, 0.0, 100.0, "floor of the band's noise (judged from the residual), N rms")
    grid_m: float = _field(0.1, 0.01, 1.0, "position grid of the comparison, m")
    cutoff_hz: float = _field(20.0, 1.0, 200.0, "low-pass of the comparison, Hz at the reported speed")
    speed_probe: float = _field(0.005, 0.0005, 0.05, "speed step of the speed sensitivity, fraction")
    force_probe: float = _field(0.05, 0.001, 0.5, "set-force step of the force sensitivity, fraction")
    # the line's vibration in a section is its run's history (en50318's light damping keeps it for
    # spans): the lines reproduce a trace only from where its pantograph began on this wire
    lead_spans: float = _field(3.0, 0.0, 1000.0, "spans between where the lines' run starts and the section (the "
                               "first one), clipped at the line's first support: where the trace's pantograph began "
                               "on this line")

    @classmethod
    def parse(cls, pairs, **given) -> "IdentifyOptions":
        """The options of `given` and of "name=value" pairs (a script's --option), each value of its
        default's type; a name that is no option is refused, naming the options."""
        default, values = cls(), dict(given)
        for pair in pairs:
            name, _, value = pair.partition("=")
            if name not in cls.__dataclass_fields__ or not value:
                raise OptionError(f"identify option {pair!r}: give name=value, the name one of "
                                  f"{', '.join(cls.__dataclass_fields__)}", field="option")
            try:
                values[name] = type(getattr(default, name))(float(value))
            except ValueError:
                raise OptionError(f"identify option {pair!r}: {value!r} is not a number", field=name) from None
        opts = cls(**values)
        opts.check()
        return opts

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
    dz_m: float  # departure from the irregularity the fit finds about it
    dz_sigma_m: float
    chi2_drop: float  # how much better the line with it explains the trace
    confidence: float = 1.0  # 1 - the chance that noise and irregularity alone gave this drop (over the candidates)
    height_m: float = 0.0  # the dropper's whole fitted dz (irregularity and defect)

    def report(self) -> dict:
        return {"span": self.span, "dropper": self.dropper, "supports": [self.span - 1, self.span],
                "x_m": round(self.x_m, 3), "dz_mm": round(1e3 * self.dz_m, 3),
                "dz_sigma_mm": round(1e3 * self.dz_sigma_m, 3), "height_dz_mm": round(1e3 * self.height_m, 3),
                "chi2_drop": round(self.chi2_drop, 2), "confidence": round(self.confidence, 6)}


@dataclass
class Identification:
    """The answer for one trace, and what it stands on."""

    defects: list  # of FoundDefect, in the order found
    speed_m_s: float  # estimated
    reported_speed_m_s: float
    set_force_N: float  # estimated
    noise_N: float  # raw-rate white-noise rms estimated from the trace above 50 Hz
    band_sigma_N: float  # the band's noise rms judged from the final residual
    correlation_m: float  # the residual's correlation length (one independent sample per this)
    chi2_healthy: float  # the design line, speed, force and pantograph fitted
    chi2_final: float
    samples: float  # independent samples in the comparison window
    # round 1: dicts span, dropper, x_m, dz_m, chi2_drop (what it as a defect lowers the objective by),
    # dz_sigma_m, detectable_dz_m (the smallest defect there that would be found), ranked
    candidates: list
    droppers: list  # every fitted dropper: dicts span, dropper, x_m, dz_m (the whole fitted height dz)
    pantograph: dict  # the pantograph's fitted parameters, fractions off its data
    tension: dict  # each wire's fitted tension, fraction off the design
    section_m: tuple
    x_m: np.ndarray  # comparison grid
    measured_N: np.ndarray  # the trace's band
    healthy_N: np.ndarray  # the design line's band at the estimated speed and force
    fitted_N: np.ndarray  # the identified line's band
    # the searched droppers where no defect up to the search's dz_max_m would be found (their
    # detectable_dz_m beyond it): the trace does not see them and the search never chooses one;
    # candidates' dicts, by position
    unseen: list = field(default_factory=list)
    lines_simulated: int = 0
    wall_s: float = 0.0
    # the call's wall time (every trace identified with it) split: the engine's time march, the
    # host's preparation of the lines (TCUD shapes, static starts, the batches' build), the search
    # (bands, fits, decisions)
    seconds: dict = field(default_factory=dict)

    def report(self) -> dict:
        """The `oclwarp identify --json` payload (mm and km/h named in the keys)."""
        return {"defects": [d.report() for d in self.defects],
                "speed_kmh": round(3.6 * self.speed_m_s, 3), "reported_speed_kmh": round(3.6 * self.reported_speed_m_s, 3),
                "set_force_N": round(self.set_force_N, 3), "noise_N": round(self.noise_N, 3),
                "band_sigma_N": round(self.band_sigma_N, 3), "correlation_m": round(self.correlation_m, 3),
                "chi2_healthy": round(self.chi2_healthy, 2), "chi2_final": round(self.chi2_final, 2),
                "independent_samples": round(self.samples, 1), "section_m": list(self.section_m),
                "candidates": [{"span": c["span"], "dropper": c["dropper"], "x_m": round(c["x_m"], 3),
                                "dz_mm": round(1e3 * c["dz_m"], 3), "chi2_drop": round(c["chi2_drop"], 2),
                                "detectable_dz_mm": _mm_or_none(c["detectable_dz_m"])}
                               for c in self.candidates],
                "unseen": [{"span": c["span"], "dropper": c["dropper"], "x_m": round(c["x_m"], 3)}
                           for c in self.unseen],
                "droppers": [{"span": c["span"], "dropper": c["dropper"], "x_m": round(c["x_m"], 3),
                              "height_dz_mm": round(1e3 * c["dz_m"], 3)} for c in self.droppers],
                "pantograph_off": {k: round(v, 4) for k, v in self.pantograph.items()},
                "tension_off": {k: round(v, 4) for k, v in self.tension.items()},
                "lines_simulated": self.lines_simulated, "wall_s": round(self.wall_s, 3),
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()}}


class _Lines:
    """Contact force of candidate lines (speed, set force, defects, pantograph, wire tension), each
    distinct one simulated once; shapes and starts from one `prepare.Preparation` per tension (the
    healthy line first, the others as its corrections); infeasible lines found before a batch."""

    def __init__(self, model: Model, section, device, precision, workers, engine, lead_spans):
        self.model, self.section, self.device, self.precision = model, section, device, precision
        self.engine, self.workers, self.lead_spans = engine, workers, lead_spans
        # one pool of host processes for the design's preparation and every tension variant's
        self.pool = RunnerPool.open(host_workers(workers))
        self.prep = Preparation(model, workers=workers, share_starts=True, pool=self.pool)
        self.preps = {None: (model, self.prep)}  # tension variant ((wire, factor), ...) -> (model, preparation)
        self.runs = {}
        self.simulated = 0
        # where the time goes: the engine's time march; the rest of simulate (shapes, static
        # starts, the batch's build); the shapes asked for outside it (which lines can be built)
        self.seconds = {"engine": 0.0, "simulate": 0.0, "shapes": 0.0}

    def _variant(self, variant):
        if variant not in self.preps:
            m = self.model
            for wire, factor in variant:
                m = tensioned(m, wire, factor)
            self.preps[variant] = (m, Preparation(m, workers=self.workers, share_starts=True, pool=self.pool))
        return self.preps[variant]

    def close(self) -> None:
        """End the preparations' pool (kept open between the stages' batches)."""
        if self.pool is not None:
            self.pool.close()

    def shapes_of(self, defect_sets, variant=None) -> list:
        """The TCUD shape of each line (of the tension variant), None where it cannot be built (a
        dropper would push)."""
        t0 = time.perf_counter()
        prep = self._variant(variant)[1]
        _ = prep.healthy
        out = [p.shape for p in prep.lines(defect_sets)]
        self.seconds["shapes"] += time.perf_counter() - t0
        return out

    def simulate(self, keys) -> None:
        from .simulate import simulate  # the engine only when lines are simulated

        todo = [k for k in dict.fromkeys(keys) if k not in self.runs]
        for variant in dict.fromkeys(k[4] for k in todo):
            model, prep = self._variant(variant)
            mine = [k for k in todo if k[4] == variant]
            # the lines that cannot be built (a dropper would push) have no run: every trace's
            # asked for at once, their shapes solved together
            shapes = self.shapes_of([k[2] for k in mine], variant)
            self.runs.update((k, None) for k, shape in zip(mine, shapes) if shape is None)
            mine = [k for k, shape in zip(mine, shapes) if shape is not None]
            for lo in range(0, len(mine), 4096):
                part = mine[lo:lo + 4096]
                scenarios = [Scenario(v, d, f, p) for v, f, d, p, _ in part]
                t0 = time.perf_counter()
                res = simulate(model, scenarios, device=self.device, precision=self.precision, section_m=self.section,
                               lead_spans=self.lead_spans, preparation=prep, engine=self.engine)
                self.seconds["simulate"] += time.perf_counter() - t0
                self.seconds["engine"] += res.engine_wall_s
                for k, run in zip(part, res.runs):
                    self.runs[k] = run
                self.simulated += len(part)


# the estimated speed is rounded to this before lines are simulated there, so that traces of one
# speed share their lines (the answer of a trace does not depend on which others are identified
# with it); the speed column takes up the rest
SPEED_QUANTUM_M_S = 0.25 / 3.6
# the probes' speed (stage B) more coarsely: traces within a km/h share the lines of their probes
# (two a dropper, most of a section's lines); the speed column (from lines 0.5 % either side) takes
# up the 0.16 % left at most, and the refinement's lines run at the fitted speed
PROBE_SPEED_QUANTUM_M_S = 1.0 / 3.6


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
    if geo is not None and not (math.isclose(geo.span_m, c.typical_span_m, rel_tol=1e-6)
                                and math.isclose(geo.dropper_interval_m, c.dropper_interval_m, rel_tol=1e-6)):
        raise OptionError(f"the trace's line has spans of {geo.span_m:g} m and droppers {geo.dropper_interval_m:g} m "
                          f"apart, the model's {c.typical_span_m:g} m and {c.dropper_interval_m:g} m: give the model "
                          f"of the trace's line", field="model")
    supports = None if trace.support_x_m is None else np.unique(trace.support_x_m)  # one per support
    if supports is not None:
        mine = np.array([c.support_x(s) for s in range(c.spans + 1)])
        if len(supports) != len(mine) or not np.allclose(supports, mine, atol=1e-6):
            raise OptionError(f"the trace's line has {len(supports)} supports ({supports[0]:g} .. {supports[-1]:g} m), "
                              f"the model's {len(mine)} (0 .. {mine[-1]:g} m): give the model of the trace's line",
                              field="model")


def _key(speed, force, defects=(), pantograph: Pantograph | None = None, tension=()):
    """A line's cache key: speed and set force to 1e-9, dz to 1e-3 mm, the pantograph where it is
    not the model's, the tension variant ((wire, factor), ...) where not the design's (so that
    equal requests of different traces share one simulation)."""
    return (round(float(speed), 9), round(float(force), 9),
            defect_key(Defect(d.span, d.dropper, round(d.dz_m, 6)) for d in defects), pantograph,
            tension_variant(tension))


def tension_variant(tension) -> tuple | None:
    """A tension variant as the lines key it: its (wire, factor) pairs off the design, sorted and
    rounded to 1e-9 (None: the design's tensions)."""
    return tuple(sorted((w, round(float(f), 9)) for w, f in tension if round(float(f), 9) != 1.0)) or None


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


WINDOW_MARGIN_M = 5.0  # trace the comparison needs either side of its window (the band's filter)


def comparison_window(section, interval) -> tuple:
    """The window a section's search compares over: a dropper's effect on the force runs on after
    the pantograph passes it, so one dropper interval before the section and half of one after
    it (a run recorded for the section goes on END_MARGIN_M past it)."""
    return section[0] - interval, section[1] + 0.5 * interval


NOISE_CUTOFF_HZ = 50.0  # the white noise is judged above this, where the line's own force is weak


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


def correlation_samples(e, floor: float) -> float:
    """Grid samples per independent sample of the residual e: its integrated autocorrelation
    1 + 2 sum rho_k over the lags before rho first falls below zero, at least `floor` (the band's
    own, for white noise)."""
    e = np.asarray(e, float) - np.mean(e)
    n = len(e)
    spec = np.fft.rfft(e, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    if acf[0] <= 0:
        return float(floor)
    rho = acf / acf[0]
    neg = np.nonzero(rho[1:] < 0)[0]
    k = int(neg[0]) + 1 if len(neg) else n
    return float(max(floor, 1.0 + 2.0 * np.sum(rho[1:k])))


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


def speed_misfits(measured, bands, force_column) -> np.ndarray:
    """Stage A's misfit of each speed's band to the measured one: the residual's sum of squares
    with the set force's column fitted to it."""
    out = []
    for b in bands:
        r = measured - b
        a = float(r @ force_column / (force_column @ force_column))
        out.append(float(np.sum((r - a * force_column) ** 2)))
    return np.array(out)


def speed_estimate(ps, misfits) -> float:
    """Stage A's speed (a fraction off the reported one) from its grid ps and their misfits: the
    minimum of the parabola through the three points about the grid's least misfit (the grid's
    end points only as the middle's neighbours)."""
    m = np.asarray(misfits, float)
    if len(m) < 3:
        return float(ps[int(np.argmin(m))])
    i = int(np.clip(np.argmin(m), 1, len(m) - 2))
    return _parabola_min(ps[i - 1:i + 2], m[i - 1:i + 2])[0]


def _quadratic(dlo, dhi, z_lo, z_hi):
    """(a, c) of the Lagrange quadratic g(z) - g(0) = a z + c z^2 through (z_lo, dlo), (0, 0), (z_hi, dhi)."""
    c = (dhi / z_hi - dlo / z_lo) / (z_hi - z_lo)
    return dhi / z_hi - c * z_hi, c


MIN_PROBE_M = 0.5e-3  # a dropper this close to pushing is not probed again below its dz


def detectable_dz(dz_sigma: float, opts) -> float:
    """The smallest defect at a dropper whose drop would pass the threshold, to first order (the
    drop about (dz / dz_sigma)^2), m; infinite where the trace gives the dropper no sigma. Beyond
    the search's dz_max_m the trace cannot tell a defect there."""
    return math.sqrt(opts.threshold) * dz_sigma if math.isfinite(dz_sigma) else math.inf


def moved_droppers(y, room, probe_dz, departure):
    """Which droppers (along the line) a line at dz y moves from where the design's quadratics
    hold: departure or more off the design, or less than a probe step (room) above slack, and the
    droppers beside them; every one where departure is 0."""
    moved = (np.abs(y) >= departure) | (np.asarray(room) < probe_dz) | (departure == 0)
    near = moved.copy()
    near[1:] |= moved[:-1]
    near[:-1] |= moved[1:]
    return near


@dataclass
class _Probe:
    """A probed dropper's quadratic model in dz, from its lines at z_lo < 0 < z_hi."""

    span: int
    dropper: int
    x_m: float
    z_lo: float
    z_hi: float
    dz_min: float  # feasible below this no longer (the dropper would push)


@dataclass
class _Fit:
    """One hypothesis fitted: the objective (data chi-square plus the priors' terms)."""

    objective: float
    chi2: float  # the data's part
    y: np.ndarray  # each probed dropper's whole dz
    delta: np.ndarray  # the defects' own dz, in the order of the hypothesis
    delta_sigma: np.ndarray
    theta: np.ndarray  # nuisances: speed (m/s), set force (N), pantograph (fractions)
    residual: np.ndarray
    hat: float  # parameters the data determine (trace of the hat matrix)


class _JointModel:
    """The band as a function of every probed dropper's dz y and the nuisances theta:
    b(y, theta) = base + sum_i [g_i(y_i) - g_i(y0_i)] + N (theta - theta0), g_i(y) = a_i u + c_i u^2
    with u = y - center_i (0: the design's probes; a dropper probed again, its dz there)
    (theta0: the nuisances the base line ran at), and the priors: y minus the defects ~ N(0, K),
    theta ~ N(theta_mean, P^-1) (the speed's mean the reported one, the others' the design)."""

    def __init__(self, A, C, N, x, lo, hi, theta_precision, opts: IdentifyOptions, z_lo=None, z_hi=None):
        self.A, self.C, self.N = A, C, N  # (m, k), (m, k), (q, k)
        self.lo, self.hi = lo, hi
        # the quadratic holds between a dropper's probes; beyond them it goes on as a straight line
        # (a parabola's vertex outside its points is no property of the line)
        self.z_lo = np.full(len(x), -np.inf) if z_lo is None else z_lo
        self.z_hi = np.full(len(x), np.inf) if z_hi is None else z_hi
        dx = np.abs(x[:, None] - x[None, :])
        K = opts.irregularity_std_m ** 2 * np.exp(-dx / opts.irregularity_corr_m) + opts.dropper_tolerance_m ** 2 * np.eye(len(x))
        self.K_inv = np.linalg.inv(K)
        self.theta_precision = theta_precision
        self.theta0 = np.zeros(len(N))
        self.theta_mean = np.zeros(len(N))  # the nuisances' prior mean
        self.center = np.zeros(len(x))  # the dz each dropper's quadratic is about

    def g(self, y):
        u = y - self.center
        uc = np.clip(u, self.z_lo, self.z_hi)
        return uc @ self.A + (uc * uc) @ self.C + (u - uc) @ self.slope(y)

    def slope(self, y):
        """d g_i / d y_i, (m, k)."""
        return self.A + 2.0 * np.clip(y - self.center, self.z_lo, self.z_hi)[:, None] * self.C

    def about(self, A, C, z_lo, z_hi, center, theta0) -> "_JointModel":
        """The same priors and bounds with each dropper's quadratic about its dz in `center`
        (between z_lo and z_hi of it), about a line run at the nuisances theta0."""
        q = copy.copy(self)
        q.A, q.C, q.z_lo, q.z_hi, q.center, q.theta0 = A, C, z_lo, z_hi, center, theta0
        return q

    def linear(self, J, theta0) -> "_JointModel":
        """The same priors and bounds with the band linear in y, of slopes J (m, k), about a line
        run at the nuisances theta0."""
        unbounded = np.full(len(J), np.inf)
        return self.about(J, np.zeros_like(J), -unbounded, unbounded, self.center, theta0)

    def fit(self, r, y0, defects, weight, iterations=12) -> _Fit:
        """Minimise weight ||r - [g(y) - g(y0)] - N theta||^2 + z K^-1 z + theta P theta, with
        y = z + E delta (delta: a free dz at each dropper index in `defects`), by Gauss-Newton."""
        m, q = len(y0), len(self.N)
        nd = len(defects)
        E = np.zeros((m, nd))
        E[list(defects), range(nd)] = 1.0
        z, delta, theta = y0.copy(), np.zeros(nd), self.theta0.copy()
        if nd:  # the defects start as the whole of their dropper's dz
            delta = y0[list(defects)].copy()
            z[list(defects)] = 0.0
        g0 = self.g(y0)
        prior = np.zeros((m + nd + q, m + nd + q))
        prior[:m, :m] = self.K_inv
        prior[m + nd:, m + nd:] = np.diag(self.theta_precision)
        mean = np.concatenate([np.zeros(m + nd), self.theta_mean])

        def state(z, delta, theta):
            y = np.clip(z + E @ delta, self.lo, self.hi)
            e = r - (self.g(y) - g0) - (theta - self.theta0) @ self.N
            chi = weight * float(e @ e)
            t = theta - self.theta_mean
            return y, e, chi, chi + float(z @ self.K_inv @ z) + float(t @ (self.theta_precision * t))

        def normal(y):
            """The Jacobian of the band in (z, delta, theta), (m + nd + q, k), and the data's
            part of the Hessian."""
            Jy = self.slope(y)  # (m, k): d band / d y_i
            J = np.concatenate([Jy, E.T @ Jy, self.N])
            return J, weight * (J @ J.T)

        y, e, chi, obj = state(z, delta, theta)
        for _ in range(iterations):
            J, D = normal(y)
            H = D + prior
            u = np.concatenate([z, delta, theta])
            grad = -weight * (J @ e) + prior @ (u - mean)
            step = np.linalg.solve(H + 1e-12 * np.trace(H) / len(H) * np.eye(len(H)), -grad)
            for _ in range(6):  # halve a step that does not lower the objective
                un = u + step
                zn, dn, tn = un[:m], un[m:m + nd], un[m + nd:]
                yn, en, chin, objn = state(zn, dn, tn)
                if objn <= obj:
                    break
                step = 0.5 * step
            else:
                break
            converged = obj - objn < 1e-9 * max(1.0, obj)
            z, delta, theta, y, e, chi, obj = zn, dn, tn, yn, en, chin, objn
            if converged:
                break
        _, D = normal(y)
        cov = np.linalg.inv(D + prior)
        hat = float(np.trace(cov @ D))
        sig = np.sqrt(np.diag(cov)[m:m + nd]) if nd else np.zeros(0)
        return _Fit(obj, chi, y, delta, sig, theta, e, hat)


class _Target:
    """One trace's identification, a generator of batches (see the module's stages)."""

    def __init__(self, trace, model: Model, lines: _Lines, opts: IdentifyOptions, section, reported_speed):
        c = model.catenary
        self.trace, self.model, self.lines, self.o = trace, model, lines, opts
        self.section = section
        self.v_rep = reported_speed
        interval = c.dropper_interval_m
        self.window = comparison_window(section, interval)
        x = trace.x_m
        lo, hi = max(x[0], self.window[0] - 3 * interval), min(x[-1], section[1] + END_MARGIN_M - 1.0)
        if not (lo <= self.window[0] - WINDOW_MARGIN_M and hi >= self.window[1] + WINDOW_MARGIN_M):
            raise OptionError(f"the trace covers {x[0]:.1f} .. {x[-1]:.1f} m; identifying defects in "
                             f"{section[0]:g} .. {section[1]:g} m needs {self.window[0] - WINDOW_MARGIN_M:.1f} .. "
                             f"{self.window[1] + WINDOW_MARGIN_M:.1f} m")
        self.band = _Band(lo, hi, self.window, opts.grid_m, opts.cutoff_hz / reported_speed)
        self.measured = self.band(x, trace.force_N)
        # grid samples per independent sample of band-limited white noise
        self.white_samples = 1.0 / (opts.grid_m * 2.0 * opts.cutoff_hz / reported_speed)
        self.gain = self.band.white_gain(x)
        # the droppers fitted: those whose effect reaches the window; defects are looked for in the section
        reach = (self.window[0] - interval, self.window[1] + interval)
        self.fitted = [p for p in dropper_points(c) if reach[0] <= p[2] <= reach[1]]
        p = model.pantograph
        self.nuisances = [n for n in PANTOGRAPH_NUISANCES if getattr(p, n) != 0.0] if opts.pantograph_prior > 0 else []
        self.tensions = list(TENSION_NUISANCES) if opts.tension_prior > 0 else []

    def law(self, v):
        return self.model.pantograph.set_force_N(v)

    def bands(self, keys):
        """Each line's band, None where it cannot be built or its run diverged."""
        runs = [self.lines.runs[k] for k in keys]
        return [None if r is None else self.band(r.x_m, r.contact_force_N) for r in runs]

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
        p_star = speed_estimate(ps, speed_misfits(self.measured, bA, SF))
        # the lines from here on run at the set-force law of the estimated speed; the set force
        # itself is a linear nuisance (the force column), so traces of one speed share them
        v = float(_snap(self.v_rep * (1.0 + p_star), PROBE_SPEED_QUANTUM_M_S))
        f_set = self.law(v)

        # B: probes at the estimated speed and force
        probes = self._probes()
        k0 = _key(v, f_set)
        kv = [_key(v * (1 + s * o.speed_probe), f_set) for s in (-1, 1)]
        kf = _key(v, f_set * (1 + o.force_probe))
        p0 = self.model.pantograph
        kq = [_key(v, f_set, (), dataclasses.replace(p0, **{n: getattr(p0, n) * (1 + o.pantograph_probe)}))
              for n in self.nuisances]
        kt = [_key(v, f_set, tension=((w, 1 + o.tension_probe),)) for w in self.tensions]
        kp = [(_key(v, f_set, (Defect(p.span, p.dropper, p.z_lo),)), _key(v, f_set, (Defect(p.span, p.dropper, p.z_hi),)))
              for p in probes]
        yield [k0, *kv, kf, *kq, *kt, *[k for pair in kp for k in pair]]
        b0 = self.bands([k0])[0]
        bv = self.bands(kv)
        cols = [(bv[1] - bv[0]) / (2 * v * o.speed_probe), (self.bands([kf])[0] - b0) / (f_set * o.force_probe)]
        cols += [(b - b0) / o.pantograph_probe for b in self.bands(kq)]
        cols += [(b - b0) / o.tension_probe for b in self.bands(kt)]
        N = np.stack(cols)
        speed_precision = 1.0 / (o.speed_prior * self.v_rep) ** 2 if o.speed_prior > 0 else 0.0
        precision = np.array([speed_precision, 0.0] + [1.0 / o.pantograph_prior ** 2] * len(kq)
                             + [1.0 / o.tension_prior ** 2] * len(kt))
        self.noise = _noise_rms(self.trace, self.lines.runs[k0], self.window)
        # the band's noise is judged from the fit's residual; the white noise above 50 Hz says
        # nothing of it where the model errs (a finer mesh's truth has 18 N there, not 5)
        self.floor2 = o.model_error_N ** 2
        A, C, kept = [], [], []
        for p, (klo, khi) in zip(probes, kp):
            blo, bhi = self.bands([klo, khi])
            if blo is None or bhi is None:
                continue
            a, cq = _quadratic(blo - b0, bhi - b0, p.z_lo, p.z_hi)
            A.append(a)
            C.append(cq)
            kept.append(p)
        self.probes = kept
        xs = np.array([p.x_m for p in kept])
        joint = _JointModel(np.array(A).reshape(len(kept), -1), np.array(C).reshape(len(kept), -1), N, xs,
                            np.array([p.dz_min for p in kept]), np.full(len(kept), o.dz_max_m), precision, o,
                            np.array([p.z_lo for p in kept]), np.array([p.z_hi for p in kept]))
        joint.theta_mean[0] = self.v_rep - v  # theta[0]: the speed off the lines' v, m/s
        self.searched = [i for i, p in enumerate(kept) if self.section[0] <= p.x_m <= self.section[1]]

        # C: the joint fit about the design line; D: about the identified line, simulated
        y0, base_key, base = np.zeros(len(kept)), k0, b0
        healthy = self._healthy(joint, self.measured - b0)
        chosen, ranked, fit, w, blind = self._select(joint, self.measured - b0, y0)
        model = joint
        for it in range(o.refine_lines):
            line = self._defects(fit.y)
            theta1, panto, tension = self._nuisance_line(v, fit.theta)
            key = _key(v + theta1[0], f_set, line, panto, tension)
            if key == base_key:
                break
            yield [key]
            b = self.bands([key])[0]
            if b is None:
                break
            # about the simulated line (its droppers and its nuisances as fitted) the band is linear
            # in y, its slopes those of the model with a secant (Broyden) correction: the change
            # simulated since the last line holds exactly (less the nuisances' columns' share), so
            # the refinement converges where the quadratic of the probes runs out; the nuisances'
            # columns act about the line's own values, where the fit finds them far off the design
            y1 = fit.y.copy()
            if it == 0 and self._model_errs(fit, w):
                model = yield from self._reprobe(joint, y1, b, v + theta1[0], f_set, panto, tension, theta1)
            else:
                J, dy = model.slope(y1), y1 - y0
                if dy @ dy > 0:
                    J = J + np.outer(dy, (b - base) - dy @ J - (theta1 - model.theta0) @ joint.N) / float(dy @ dy)
                model = joint.linear(J, theta1)
            y0, base_key, base = y1, key, b
            chosen, _, fit, w, _ = self._select(model, self.measured - base, y0, blind)
        fitted = self.measured - fit.residual
        s2, tau = self._band_variance(fit, w)
        found = []
        for j, i in enumerate(chosen):
            p = kept[i]
            # the objective's drop that this defect gives on top of the other chosen ones
            drop = model.fit(self.measured - base, y0, [q for q in chosen if q != i], w).objective - fit.objective
            confidence = 1.0 - min(1.0, len(self.searched) * float(chi2_dist.sf(max(drop, 0.0), 1)))
            found.append(FoundDefect(p.span, p.dropper, p.x_m, round(float(fit.delta[j]), 6), float(fit.delta_sigma[j]),
                                     drop, confidence, round(float(fit.y[i]), 6)))
        cands = [{"span": kept[i].span, "dropper": kept[i].dropper, "x_m": kept[i].x_m, "dz_m": dz, "chi2_drop": drop,
                  "dz_sigma_m": sig, "detectable_dz_m": detectable_dz(sig, o)}
                 for i, dz, drop, sig in ranked]
        return Identification(
            defects=found, speed_m_s=float(v + fit.theta[0]), reported_speed_m_s=self.v_rep,
            set_force_N=float(f_set + fit.theta[1]), noise_N=self.noise, band_sigma_N=math.sqrt(s2),
            correlation_m=tau * o.grid_m, chi2_healthy=healthy * w,
            chi2_final=fit.chi2, samples=len(self.measured) / tau, candidates=cands,
            unseen=sorted((c for c, (i, *_) in zip(cands, ranked) if i in blind), key=lambda c: c["x_m"]),
            droppers=[{"span": p.span, "dropper": p.dropper, "x_m": p.x_m, "dz_m": float(y)} for p, y in zip(kept, fit.y)],
            pantograph={n: float(t) for n, t in zip(self.nuisances, fit.theta[2:])},
            tension={w: float(t) for w, t in zip(self.tensions, fit.theta[2 + len(self.nuisances):])},
            section_m=tuple(self.section), x_m=self.band.x[self.band.inside], measured_N=self.measured,
            healthy_N=b0, fitted_N=fitted, wall_s=time.perf_counter() - t0)

    # -- the fit's pieces ------------------------------------------------------------------------

    def _samples(self, residual) -> float:
        return correlation_samples(residual, self.white_samples)

    def _weight(self, residual, hat) -> float:
        """1 / (noise variance x grid samples per independent sample), from a fit's residual: its
        variance over the independent samples left after the fit's parameters, at least the floor."""
        tau = self._samples(residual)
        n_ind = len(residual) / tau
        s2 = float(residual @ residual) / len(residual) * n_ind / max(n_ind - hat, 1.0)
        return 1.0 / (max(s2, self.floor2) * tau)

    def _healthy(self, joint, r) -> float:
        """||r - N theta||^2 of the design line with only the nuisances fitted (no irregularity);
        the caller weighs it with the final fit's noise."""
        coef, *_ = np.linalg.lstsq(joint.N.T, r, rcond=None)
        e = r - joint.N.T @ coef
        return float(e @ e)

    def _select(self, joint, r, y0, blind=None):
        """Defects added one at a time while the objective drops by more than the threshold (each
        drop judged on the noise of the fit with the new defect); the round-1 ranking, and the
        droppers never chosen: those the trace cannot see (`detectable_dz`: a defect there up to
        dz_max_m would not pass the threshold; a wire out of running over an overlap), where the
        fit's weak direction would take up model error as a defect near the search's limit.
        blind: those droppers (None: judged from this fit's round 1)."""
        o = self.o
        white2 = max(self.noise ** 2 * self.gain, self.floor2)  # a first weight, before any residual
        f0 = joint.fit(r, y0, [], 1.0 / (white2 * self.white_samples))
        w = self._weight(f0.residual, f0.hat)
        base = joint.fit(r, y0, [], w)
        w = self._weight(base.residual, base.hat)
        base = joint.fit(r, y0, [], w)
        chosen, ranked = [], None
        while len(chosen) < o.max_defects:
            trials = [(i, joint.fit(r, y0, chosen + [i], w)) for i in self.searched if i not in chosen]
            trials.sort(key=lambda t: t[1].objective)
            if ranked is None:
                ranked = [(i, float(f.delta[-1]), base.objective - f.objective, float(f.delta_sigma[-1]))
                          for i, f in trials]
                if blind is None:
                    blind = {i for i, _, _, sig in ranked if not detectable_dz(sig, o) <= o.dz_max_m}
            trials = [t for t in trials if t[0] not in blind]
            if not trials:
                break
            i, best = trials[0]
            w1 = self._weight(best.residual, best.hat)  # the F-test: the noise of the fuller fit
            b1 = joint.fit(r, y0, chosen, w1)
            best = joint.fit(r, y0, chosen + [i], w1)
            if not b1.objective - best.objective > o.threshold:
                break
            chosen.append(i)
            base, w = best, w1
        return chosen, ranked or [], base, w, blind or set()

    def _nuisance_line(self, v, theta):
        """The nuisances a refinement's line runs at: the fitted speed, pantograph and tensions,
        rounded (SPEED_QUANTUM_M_S, PANTOGRAPH_QUANTUM, TENSION_QUANTUM); as theta (the speed
        off v; the set force 0: the line runs at v's), the pantograph (None: the model's) and the
        tension variant."""
        q = len(self.nuisances)
        dv = float(_snap(v + theta[0], SPEED_QUANTUM_M_S)) - v
        tp = np.round(theta[2:2 + q] / PANTOGRAPH_QUANTUM) * PANTOGRAPH_QUANTUM
        tt = np.round(theta[2 + q:] / TENSION_QUANTUM) * TENSION_QUANTUM
        p0 = self.model.pantograph
        panto = (dataclasses.replace(p0, **{n: getattr(p0, n) * (1 + float(t)) for n, t in zip(self.nuisances, tp)})
                 if np.any(tp != 0) else None)
        tension = tuple((w, 1 + float(t)) for w, t in zip(self.tensions, tt))
        return np.concatenate([[dv, 0.0], tp, tt]), panto, tension

    def _band_variance(self, fit, w):
        """The band's noise variance per grid sample as a fit of weight w judges it, and its
        residual's grid samples per independent sample."""
        tau = self._samples(fit.residual)
        return 1.0 / (w * tau), tau

    def _model_errs(self, fit, w) -> bool:
        """Whether the band's noise judged from a fit's residual exceeds the white noise's by
        `reprobe_ratio` (in variance): what is left is the model's error."""
        return self._band_variance(fit, w)[0] > self.o.reprobe_ratio * max(self.noise ** 2 * self.gain, self.floor2)

    def _reprobe(self, joint, y1, b1, speed, f_set, panto, tension, theta1):
        """The fitted droppers that the identified line y1 moves (`reprobe_departure_m`) probed
        again about it (simulated: band b1, run at speed, set force f_set, the pantograph panto
        and the tensions, the nuisances theta1): each one's quadratic through its two new lines
        and b1, about its dz there. A dropper not moved, or whose new probes cannot be built (it
        would push), keeps its quadratic of the design's probes. Yields the lines; returns the
        model."""
        o = self.o
        A, C, z_lo, z_hi, center = (a.copy() for a in (joint.A, joint.C, joint.z_lo, joint.z_hi, joint.center))
        room = y1 - np.array([p.dz_min for p in self.probes])  # how far each may be lowered before it would push
        again = moved_droppers(y1, room, o.probe_dz_m, o.reprobe_departure_m)
        todo = [(i, self._lower_probe(room[i]), o.probe_dz_m) for i in range(len(y1)) if again[i] and room[i] >= MIN_PROBE_M]
        lines = [self._defects(np.where(np.arange(len(y1)) == i, y1 + dz, y1)) for i, lo, hi in todo for dz in (lo, hi)]
        keys = [_key(speed, f_set, line, panto, tension) for line in lines]
        todo = [(t, keys[2 * k:2 * k + 2]) for k, t in enumerate(todo)]
        yield keys  # a pair of which one line cannot be built keeps the design's quadratic
        for (i, lo, hi), pair in todo:
            blo, bhi = self.bands(pair)
            if blo is None or bhi is None:
                continue
            (A[i], C[i]), z_lo[i], z_hi[i], center[i] = _quadratic(blo - b1, bhi - b1, lo, hi), lo, hi, y1[i]
        return joint.about(A, C, z_lo, z_hi, center, theta1)

    def _lower_probe(self, room) -> float:
        """The lower probe's step for a dropper that may be lowered by room before it would push:
        `probe_dz_m`, or short of where the line says it goes slack."""
        return -min(self.o.probe_dz_m, 0.8 * room)

    def _defects(self, y) -> tuple:
        """Every fitted dropper at its dz, as the line's defects (TCUD builds them as it builds one)."""
        return tuple(Defect(p.span, p.dropper, round(float(z), 6)) for p, z in zip(self.probes, y) if abs(z) >= 1e-5)

    def _probes(self) -> list:
        """Every fitted dropper's probe lines; the lower probe kept feasible (a lowered dropper
        loses tension about linearly with dz, and past zero it would have to push)."""
        o, lines = self.o, self.lines
        healthy = lines.shapes_of([()])[0]
        his = lines.shapes_of([(Defect(s, d, o.probe_dz_m),) for s, d, _ in self.fitted])
        out = []
        for (s, d, x), hi in zip(self.fitted, his):
            if hi is None:
                continue
            e = lines.prep.mesh.dropper_element(s, d)
            t0, t1 = healthy.dropper_tension[e], hi.dropper_tension[e]
            slope = (t1 - t0) / o.probe_dz_m
            # just short of where the line says it goes slack; a point past the true limit is
            # found infeasible by its TCUD and left out
            dz_min = max(-o.dz_max_m, 0.98 * (-t0 / slope if slope > 0 else -o.dz_max_m))
            out.append(_Probe(s, d, x, round(self._lower_probe(-dz_min), 6), o.probe_dz_m, dz_min))
        los = lines.shapes_of([(Defect(p.span, p.dropper, p.z_lo),) for p in out])
        return [p for p, lo in zip(out, los) if lo is not None]


def identify_many(traces, model: Model, *, section_m=None, sections_m=None, speeds_m_s=None,
                  options: IdentifyOptions | None = None, device: str | None = None, precision: int = 64,
                  workers: int | None = None, engine=None) -> list:
    """Identify the defects behind each trace (`analysis.trace.Trace`) on the line `model`; one
    batch of the engine per stage serves every trace. section_m: the searched section (default:
    the trace's own, else the model's central one); sections_m: one section per trace instead
    (the lines then run over all of them, each shared by every section); speeds_m_s: the
    reported speed of each trace (default: the trace's `speed_m_s`)."""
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
    if sections_m is not None and len(sections_m) != len(traces):
        raise OptionError(f"sections_m has {len(sections_m)} sections for {len(traces)} traces: give one a trace",
                          field="section_m")
    for k, tr in enumerate(traces):
        sec = (tuple(sections_m[k]) if sections_m is not None else tuple(section_m) if section_m is not None
               else (tr.section_m or central_section(c.line.support_x)))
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
    lines = _Lines(model, (min(s[0] for s in sections), max(s[1] for s in sections)), device, precision, workers, engine,
                   o.lead_spans)
    targets = [_Target(tr, model, lines, o, sec, v) for tr, sec, v in zip(traces, sections, speeds)]
    t0 = time.perf_counter()
    try:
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
    finally:
        lines.close()
    wall = time.perf_counter() - t0
    sec = lines.seconds
    split = {"engine": sec["engine"], "host_preparation": sec["simulate"] - sec["engine"] + sec["shapes"],
             "search": wall - sec["simulate"] - sec["shapes"]}
    for r in results:
        r.lines_simulated, r.wall_s, r.seconds = lines.simulated, wall, split
    return results


def identify(trace, model: Model, **kwargs) -> Identification:
    """The defects behind one trace (see `identify_many`)."""
    return identify_many([trace], model, **kwargs)[0]


def inspection_sections(trace, model: Model, spans_per_section: int = 2) -> list:
    """The sections of `spans_per_section` spans, support to support, that the trace covers with
    the margins a section's search needs (its `comparison_window` and WINDOW_MARGIN_M either
    side), in order along the line."""
    c = model.catenary
    interval, x0, x1 = c.dropper_interval_m, float(trace.x_m[0]), float(trace.x_m[-1])
    out = []
    for s in range(0, c.spans - spans_per_section + 1, spans_per_section):
        sec = (c.support_x(s), c.support_x(s + spans_per_section))
        w0, w1 = comparison_window(sec, interval)
        if x0 <= w0 - WINDOW_MARGIN_M and x1 >= w1 + WINDOW_MARGIN_M:
            out.append(sec)
    if not out:
        w0, w1 = comparison_window((0.0, 0.0), interval)  # how far the window reaches past a section
        before, after = WINDOW_MARGIN_M - w0, w1 + WINDOW_MARGIN_M
        raise OptionError(f"the trace covers {x0:.1f} .. {x1:.1f} m: no section of {spans_per_section} spans lies inside "
                          f"it with its margins ({before:.1f} m before, {after:.1f} m after)")
    return out


SUSPECT_COLUMNS = ("section_x0_m", "section_x1_m", "span", "dropper", "support_before", "support_after", "x_m",
                   "dz_mm", "dz_sigma_mm", "height_dz_mm", "confidence", "chi2_drop")


def identify_line(trace, model: Model, *, spans_per_section: int = 2, speed_m_s: float | None = None,
                  **kwargs) -> list:
    """A whole inspection run: every section the trace covers (`inspection_sections`) searched in
    the same batches of the engine; one Identification a section, in order along the line.
    speed_m_s: the reported speed (default: the trace's own)."""
    secs = inspection_sections(trace, model, spans_per_section)
    speeds = None if speed_m_s is None else [speed_m_s] * len(secs)
    return identify_many([trace] * len(secs), model, sections_m=secs, speeds_m_s=speeds, **kwargs)


def suspects(results) -> list:
    """One table for the line: a row (SUSPECT_COLUMNS, mm where named) for each defect of each
    section, in order along the line."""
    rows = []
    for r in results:
        for rep in (d.report() for d in r.defects):
            rows.append(dict(section_x0_m=r.section_m[0], section_x1_m=r.section_m[1], span=rep["span"],
                             dropper=rep["dropper"], support_before=rep["supports"][0], support_after=rep["supports"][1],
                             **{k: rep[k] for k in SUSPECT_COLUMNS[6:]}))
    return sorted(rows, key=lambda row: row["x_m"])
