"""What a run is asked for and what it returns: scenarios, runs, results, and the run's plan.

Below both solvers (the Warp engine and the implicit reference), so that neither imports the
other to share them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import analysis
from .io import atomic_savez
from .errors import OptionError, check_speed
from .model import Defect, Model, Pantograph

MAX_DURATION_S = 600.0  # simulated seconds of one run
END_MARGIN_M = 10.0  # run this far past the section so the zero-phase filter has data


@dataclass(frozen=True)
class Scenario:
    """One instance: SI units. set_force_N None: the pantograph's set-force law at this speed."""

    speed_m_s: float
    defects: tuple = ()
    set_force_N: float | None = None
    pantograph: Pantograph | None = None

    def train(self, model: Model) -> tuple:
        """The pantographs this scenario runs, leading first: its own leading one where it gives
        one, the model's further ones behind it."""
        return ((self.pantograph or model.pantograph),) + model.pantographs[1:]

    def set_forces_N(self, model: Model) -> np.ndarray:
        """Each pantograph's set force: set_force_N for the leading one where given, else each
        one's set-force law at this speed."""
        return np.array([self.set_force_N if (q == 0 and self.set_force_N is not None) else p.set_force_N(self.speed_m_s)
                         for q, p in enumerate(self.train(model))])

    def check(self, model: Model) -> None:
        check_speed(self.speed_m_s, moving=False)
        Defect.check_all(self.defects, model.catenary)
        if self.set_force_N is not None and not 0.0 < self.set_force_N <= 1000.0:
            raise OptionError(f"set_force_N {self.set_force_N:g} N is out of range: allowed 0 < F <= 1000 N "
                              f"(a pantograph presses on the wire)", field="set_force_N")


@dataclass
class PantographTrace:
    """One pantograph's outputs in a run (samples at the run's rate)."""

    distance_m: float  # behind the leading pantograph
    set_force_N: float
    x_m: np.ndarray
    contact_force_N: np.ndarray
    head_m: np.ndarray
    frame_m: np.ndarray
    stats: dict | None
    # its `analysis.Filtered` where the run made one (a study's analysis reads it, not filters again)
    filtered: analysis.Filtered | None = field(default=None, repr=False, compare=False)


@dataclass
class Run:
    """The outputs of one instance (samples at `rate_hz`): the leading pantograph's in the
    fields, every further pantograph of the train in `trailing` (nearest first)."""

    scenario: Scenario
    set_force_N: float
    t_s: np.ndarray
    x_m: np.ndarray  # pantograph position
    contact_force_N: np.ndarray  # raw, each sample the mean over its solver steps
    head_m: np.ndarray  # head height minus the design contact-wire height H
    frame_m: np.ndarray  # lower-frame displacement from where its spring k1 is unloaded
    uplift_support_m: np.ndarray  # (samples, supports) registration-point uplift
    diverged_at_s: float | None
    stats: dict | None
    trailing: tuple = ()  # of PantographTrace
    filtered: analysis.Filtered | None = field(default=None, repr=False, compare=False)  # the leading trace's
    # a line of several tension sections: the leading pantograph's force on each section's
    # contact wire (sections, samples), and the statistics of each section's plain part and of
    # each overlap it passed (dicts of zone, x_m, stats)
    wire_force_N: np.ndarray | None = None
    zone_stats: tuple = ()

    @classmethod
    def from_traces(cls, scenario, t_s, traces, uplift_support_m, diverged_at_s, **extra) -> "Run":
        """A run from every pantograph's trace (leading first)."""
        lead = traces[0]
        return cls(scenario, lead.set_force_N, t_s, lead.x_m, lead.contact_force_N, lead.head_m, lead.frame_m,
                   uplift_support_m, diverged_at_s, lead.stats, tuple(traces[1:]), lead.filtered, **extra)

    @property
    def pantographs(self) -> tuple:
        """Every pantograph's trace, leading first."""
        lead = PantographTrace(0.0, self.set_force_N, self.x_m, self.contact_force_N, self.head_m, self.frame_m,
                               self.stats, self.filtered)
        return (lead,) + tuple(self.trailing)


@dataclass
class SimulationResult:
    runs: list
    dt_s: float
    dt_limit_s: float
    steps: int
    rate_hz: float
    wall_s: float
    engine_wall_s: float  # the time stepping alone (host preparation excluded)
    device: str
    precision: int
    section_m: tuple
    support_x_m: np.ndarray
    positions: dict = field(default_factory=dict)  # instance -> (n_snapshots, n_nodes, 3) node positions
    positions_t_s: np.ndarray | None = None
    shapes: list = field(default_factory=list)  # the TCUD shape of every instance
    final_u_m: np.ndarray | None = None  # (B, n, 3) displacements from the TCUD shapes at the end
    final_v_m_s: np.ndarray | None = None  # (B, n, 3) velocities (half step) at the end
    final_y_m: np.ndarray | None = None  # (B P, 3) pantograph displacements at the end (row b P + q)
    final_yd_m_s: np.ndarray | None = None  # (B P, 3) their velocities (half step)
    kernel: dict = field(default_factory=dict)  # how the engine ran: kernel, block_dim, parts, owned
    span_length_m: float = float("nan")  # the line's structural wavelengths, for the analysis of a saved run
    dropper_interval_m: float = float("nan")
    span_lengths_m: tuple = ()  # the distinct lengths of the spans over the section
    overlaps_m: tuple = ()  # (x0, x1) of every overlap of the line

    def save(self, path) -> None:
        """npz: per-instance arrays with a leading axis of length B, dropped for a single run;
        per-pantograph arrays (x_m, contact_force_N, head_m, frame_m) with an axis of length P
        before the samples where the train has several pantographs (pantograph_distance_m: (P,)
        behind the leading one)."""
        r = self.runs
        rows = (lambda a: a[0]) if len(r) == 1 else (lambda a: a)
        stack = lambda name: rows(np.stack([getattr(q, name) for q in r]))
        P = len(r[0].pantographs)
        by_panto = (lambda name: rows(np.stack([np.stack([getattr(p, name) for p in q.pantographs]) for q in r]))) \
            if P > 1 else stack
        atomic_savez(
            path, t_s=r[0].t_s, x_m=by_panto("x_m"), contact_force_N=by_panto("contact_force_N"),
            head_m=by_panto("head_m"), frame_m=by_panto("frame_m"), uplift_support_m=stack("uplift_support_m"),
            pantograph_distance_m=np.array([p.distance_m for p in r[0].pantographs]),
            support_x_m=self.support_x_m, speed_m_s=rows(np.array([q.scenario.speed_m_s for q in r])),
            set_force_N=rows(np.array([q.set_force_N for q in r])), dt_s=self.dt_s, rate_hz=self.rate_hz,
            section_m=np.array(self.section_m), span_length_m=self.span_length_m,
            dropper_interval_m=self.dropper_interval_m, span_lengths_m=np.array(self.span_lengths_m, dtype=float),
            overlaps_m=np.array(self.overlaps_m, dtype=float).reshape(-1, 2),
            diverged_at_s=rows(np.array([np.nan if q.diverged_at_s is None else q.diverged_at_s for q in r])))


def passage_window_m(distances, span_length_m: float):
    """How near a pantograph must be to a registration point for that point's uplift to count
    as its own passage: half the train's closest spacing, at most a span; None for a single
    pantograph (the whole run counts)."""
    if len(distances) < 2:
        return None
    return min(0.5 * float(np.min(np.diff(distances))), span_length_m)


def defect_key(defects) -> tuple:
    return tuple(sorted(defects, key=lambda d: (d.span, d.dropper)))


def run_plan(c, slowest_m_s, section_m=None, lead_spans=3.0, duration_s=None, train_length_m=0.0):
    """Analysis section, the leading pantograph's start position and the duration of a run
    (shared by the reference solver). A train of several pantographs (its last one
    train_length_m behind the leading one) starts with its last pantograph on the line (at or
    past the first support) and runs until that one has passed the section; the leading one
    must stay on the line, before the last support."""
    slowest_m_s = float(slowest_m_s)  # a Python float: a speed near zero overflows its time to inf, not a warning
    section = tuple(section_m) if section_m is not None else analysis.central_section(c.line.support_x)
    if not (0.0 <= section[0] < section[1] <= c.length_m):
        raise OptionError(f"section_m {section} is out of range: allowed 0 <= x0 < x1 <= {c.length_m:g} m",
                          field="section_m")
    x0 = max(section[0] - lead_spans * c.typical_span_m, train_length_m)
    if train_length_m > 0.0:
        if x0 >= section[0]:
            raise OptionError(f"the train ({train_length_m:g} m from first to last pantograph) does not fit before the "
                             f"section {section[0]:g}-{section[1]:g} m: its leading pantograph would start at "
                             f"{x0:g} m, inside it; allowed: a section starting past {train_length_m:g} m "
                              f"(a later section_m, more spans or a shorter spacing_m)", field="section_m")
        if duration_s is None and section[1] + END_MARGIN_M + train_length_m > c.length_m:
            raise OptionError(f"the train ({train_length_m:g} m) does not fit after the section: its leading pantograph "
                             f"would run to {section[1] + END_MARGIN_M + train_length_m:g} m, past the last support "
                             f"at {c.length_m:g} m; allowed: a section ending before "
                             f"{c.length_m - END_MARGIN_M - train_length_m:g} m (an earlier section_m, more spans "
                              f"or a shorter spacing_m)", field="section_m")
    if duration_s is None:
        if slowest_m_s <= 0.0:
            raise OptionError("speed 0 km/h is out of range for a run along the line: allowed > 0 "
                              "(a run at standstill needs its duration, simulate(duration_s=...))", field="speed_m_s")
        path_m = section[1] + END_MARGIN_M - (x0 - train_length_m)
        if path_m > MAX_DURATION_S * slowest_m_s:
            raise OptionError(f"speed {3.6 * slowest_m_s:g} km/h is too slow for this run: {path_m:g} m would take "
                              f"{path_m / slowest_m_s:.4g} s; allowed up to {MAX_DURATION_S:g} s, a speed of at least "
                              f"{3.6 * path_m / MAX_DURATION_S:.3g} km/h here", field="speed_m_s")
        duration_s = path_m / slowest_m_s
    if not 0.0 < duration_s <= MAX_DURATION_S:
        raise OptionError(f"duration_s {duration_s:g} s is out of range: allowed 0 .. 600 s", field="duration_s")
    return section, x0, duration_s
