"""One call from model and scenarios to contact-force results: `simulate(model, scenarios)`.

Each scenario is one instance of the batch: its own defects (hence TCUD shape), speed, set
force and leading pantograph; the model's further pantographs (`Model.trailing_pantographs`)
follow it at their distances on every instance. The pantographs start at rest in static
contact, the leading one `lead_spans` spans ahead of the analysis section, and run at constant
speed until the last one is just past it (`results.run_plan`). The steps: TCUD shapes, static
starts, the time step, the batch on the engine (`engine.run_batch`), the runs.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from oclwarp.kernels.interface import CONTACT_SLOTS

from . import analysis
from .engine import BatchModel, EngineOptions, ExplicitSolver, run_batch, stable_step
from .errors import OptionError
from .layouts import choose_layout, resolve_layout
from .model import Model
from .pool import progress_bar
from .prepare import Contact, Preparation
from .results import PantographTrace, Run, Scenario, SimulationResult, passage_window_m, run_plan

__all__ = ["Scenario", "Run", "SimulationResult", "EngineOptions", "simulate", "default_device"]

log = logging.getLogger("oclwarp.simulate")

SAFETY = 0.9  # fraction of the critical step


def default_device() -> str:
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


@dataclass
class _Starts:
    """Every instance's start: wire displacements, and per pantograph its state, k1's rest and
    start position."""

    U: np.ndarray  # (B, n, 3)
    y: np.ndarray  # (B, P, 3)
    frame_rest_m: np.ndarray  # (B, P)
    x_start: np.ndarray  # (B, P)


def _starts(prep: Preparation, scenarios, trains, set_force, x_start) -> _Starts:
    """Static contact at x_start (P,) of every instance (`Preparation.starts_of`)."""
    B, P = set_force.shape
    out = _Starts(np.zeros((B, prep.mesh.n_nodes, 3)), np.zeros((B, P, 3)), np.zeros((B, P)), np.tile(x_start, (B, 1)))
    contacts = [Contact.of(x_start, set_force[b], trains[b]) for b in range(B)]
    for b, st in enumerate(prep.starts_of([s.defects for s in scenarios], contacts)):
        out.U[b], out.y[b], out.frame_rest_m[b] = st.U, st.y, st.frame_rest_m
    return out


def _time_step(mesh, shape, pantos, beta, axial_damping, rate_hz, dt_s):
    """(dt, steps per sample, sample rate, stability limit): the limit rounded down to a whole
    number of steps per sample, or the user's dt checked against it."""
    limit, omega = stable_step(mesh, shape, pantos, beta, axial_damping)
    limit *= SAFETY
    if dt_s is None:
        n_sub = max(1, math.ceil(1.0 / (rate_hz * limit)))
        return 1.0 / (rate_hz * n_sub), n_sub, rate_hz, limit
    if dt_s > limit:
        raise OptionError(f"dt_s {dt_s:.3e} s is above the stability limit {limit:.3e} s "
                         f"({SAFETY:g} x critical step, omega_max {omega:.0f} rad/s)", field="dt_s")
    per_sample = rate_hz * dt_s
    per_sample = 1.0 / per_sample if per_sample > 0.0 else math.inf  # a subnormal dt_s: no finite count
    if not per_sample <= MAX_STEPS:  # one sample alone past the bound (and a count no int or float holds)
        _refuse_steps(dt_s, per_sample, "one sample alone")
    n_sub = max(1, round(per_sample))
    return dt_s, n_sub, 1.0 / (n_sub * dt_s), limit


def _runs(scenarios, out, diverged, set_force, frame_rest, distances, t, dt_s, n_sub, x0, speed, rate_hz, section,
          mesh, pantograph) -> list:
    """One Run per instance (a PantographTrace per further pantograph); a diverged instance's
    samples from its divergence on are NaN. With several pantographs each one's registration
    uplift is that of its own passage (`passage_window_m`)."""
    B, P = set_force.shape
    per = {k: out.samples[k].reshape(B, P, -1) for k in ("force", "x", "head", "frame")}
    window = passage_window_m(distances, mesh.catenary.typical_span_m)
    # every trace filtered in one call (a diverged one's rows are not read); none without contact
    filtered = analysis.Filtered.of_batch(t, per["x"].reshape(B * P, -1), per["force"].reshape(B * P, -1),
                                          rate_hz) if pantograph else None
    runs = []
    for b, s in enumerate(scenarios):
        up = out.samples["uplift"][b]
        f, x, head, frame = (per[k][b] for k in ("force", "x", "head", "frame"))
        frame = frame - frame_rest[b][:, None]  # from where k1 is unloaded
        div = None
        if diverged[b] >= 0:
            div = diverged[b] * dt_s
            k = max(0, diverged[b] // n_sub - 1)
            for arr in (f, x, head, frame):  # (P, samples)
                arr[:, k:] = np.nan
            up[k:] = np.nan
            log.warning("instance %d diverged at t = %.4f s (x = %.1f m); the others carry on",
                        b, div, x0 + speed[b] * div)
        traces = []
        for q in range(P):
            stats = None
            flt = filtered[b * P + q] if pantograph and div is None else None
            if flt is not None:
                try:
                    stats = analysis.contact_stats(t, x[q], f[q], rate_hz, section, up, mesh.support_x, window,
                                                   filtered=flt)
                except ValueError as exc:
                    log.warning("instance %d, pantograph %d: %s", b, q + 1, exc)
            traces.append(PantographTrace(float(distances[q]), float(set_force[b, q]), x[q], f[q], head[q], frame[q],
                                          stats, flt))
        extra = {}
        if len(mesh.contact_wires) > 1:
            extra = _sections_of_run(mesh.catenary, out.samples, b, P, t, x[0], f[0], rate_hz, up, mesh, window,
                                     traces[0].filtered, section)
        runs.append(Run.from_traces(s, t, traces, up, div, **extra))
    return runs


def zones(c) -> list:
    """(name, x0, x1) of each tension section's plain part and of each overlap, by x."""
    out = []
    ov = c.overlaps
    for sec in c.sections:
        a = c.support_x(ov[sec.index - 1][1]) if sec.index > 0 else 0.0
        b = c.support_x(ov[sec.index][0]) if sec.index < len(ov) else c.length_m
        out.append((f"section {sec.index + 1}", a, b))
        if sec.index < len(ov):
            out.append((f"overlap {sec.index + 1}-{sec.index + 2}", c.support_x(ov[sec.index][0]),
                        c.support_x(ov[sec.index][1])))
    return out


def _sections_of_run(c, samples, b, P, t, x, f, rate_hz, up, mesh, window, filtered, section) -> dict:
    """The leading pantograph's force on each section's contact wire (from its two contact
    slots) and the statistics of every zone (`zones`) within the analysis section (the part of
    it there)."""
    W, S = len(mesh.contact_wires), CONTACT_SLOTS
    sf = samples["slot_force"].reshape(-1, P, S, t.size)[b, 0]
    first = samples["slot_wire"].reshape(-1, P, t.size)[b, 0].astype(int)
    wire = np.zeros((W, t.size))
    cols = np.arange(t.size)
    for j in range(S):
        k = first + j
        ok = (k >= 0) & (k < W)
        np.add.at(wire, (k[ok], cols[ok]), sf[j][ok])
    rows = []
    for name, a, z in zones(c):
        a, z = max(a, section[0]), min(z, section[1])
        if z - a < 1.0:
            continue
        try:
            st = analysis.contact_stats(t, x, f, rate_hz, (a, z), up, mesh.support_x, window, filtered=filtered)
        except ValueError:  # too few samples there
            continue
        rows.append({"zone": name, "x_m": [a, z], "stats": st})
    return {"wire_force_N": wire, "zone_stats": tuple(rows)}


MAX_STEPS = 100_000_000  # steps of one run: about a day of CPU on the default mesh
MIN_SECTION_SAMPLES = 50  # samples of the analysis section, the fewest its statistics take


def _check_work(section, speed, rate_hz, dt_s, steps, pantograph) -> None:
    """Refuse a run that cannot give an answer (a section too short for its statistics) or
    whose work is out of bounds, before it starts."""
    fastest = float(np.max(speed))
    if pantograph and fastest > 0.0:
        samples = (section[1] - section[0]) / fastest * rate_hz
        if samples < MIN_SECTION_SAMPLES:
            raise OptionError(f"section_m {section[0]:g} .. {section[1]:g} m holds {samples:.0f} samples at "
                              f"{3.6 * fastest:g} km/h and {rate_hz:g} Hz; allowed a section of at least "
                              f"{MIN_SECTION_SAMPLES * fastest / rate_hz:.3g} m ({MIN_SECTION_SAMPLES} samples)",
                              field="section_m")
    if steps > MAX_STEPS:
        _refuse_steps(dt_s, steps, "the run")


def _refuse_steps(dt_s: float, steps: float, what: str):
    raise OptionError(f"dt_s {dt_s:.3g} s: {what} would take {steps:.3g} steps; allowed up to {MAX_STEPS:.0e} "
                      f"(a larger dt_s or a higher speed)", field="dt_s")


def simulate(model: Model, scenarios, *, device: str | None = None, precision: int = 64, dt_s: float | None = None,
             section_m: tuple | None = None, lead_spans: float = 3.0, duration_s: float | None = None,
             rate_hz: float = 1000.0, pantograph: bool = True, damping: bool = True, axial_damping: bool = False,
             record: dict | None = None, position_rate_hz: float = 50.0, preparation: Preparation | None = None,
             workers: int | None = None, engine: EngineOptions | None = None,
             progress: bool = False) -> SimulationResult:
    """Run a batch of scenarios (one instance each) on one model.

    axial_damping: stiffness damping on the cables' whole tangent, as the implicit reference has
    it (a smaller stable step); by default on its transverse part only (docs/model.md).
    record: {instance: True} to keep node positions of those instances at `position_rate_hz`.
    preparation: the shapes and starts already solved, kept and added to across calls
    (`prepare.Preparation`, of this model); workers: its processes where none is given
    (default: every core this process may use; 1 keeps the host preparation in this process).
    engine: the engine's knobs and test hooks (EngineOptions). progress: a bar on stderr of the
    simulated seconds, their rate and the time left (where stderr is a terminal)."""
    t_wall = time.perf_counter()
    opt = EngineOptions() if engine is None else engine
    scenarios = list(scenarios)
    if not scenarios:
        raise OptionError("no scenarios: give at least one")
    for s in scenarios:
        s.check(model)
    if dt_s is not None and not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise OptionError(f"dt_s {dt_s!r} is out of range: allowed > 0 s, up to the stability limit", field="dt_s")
    if not 500.0 <= rate_hz <= 20000.0:
        raise OptionError(f"rate_hz {rate_hz:g} is out of range: allowed 500 .. 20000 (>= 1 kHz recommended)",
                          field="rate_hz")
    device = default_device() if device is None else device
    c = model.catenary
    if preparation is None:
        preparation = Preparation(model, workers=workers)
    elif preparation.model != model:
        raise OptionError("preparation: it holds the lines of another model; give one of this model",
                          field="preparation")
    mesh = preparation.mesh
    inst_shape = preparation.shapes_of([s.defects for s in scenarios])
    distances = np.array(model.distances_m)
    trains = [s.train(model) for s in scenarios]
    set_force = np.array([s.set_forces_N(model) for s in scenarios])
    speed = np.array([s.speed_m_s for s in scenarios])
    section, x0, duration_s = run_plan(c, speed.min(), section_m, lead_spans, duration_s, model.train_length_m)
    beta = c.rayleigh_beta_s if damping else 0.0
    dt_s, n_sub, rate_hz, limit = _time_step(mesh, inst_shape[0], [p for t in trains for p in t], beta, axial_damping,
                                             rate_hz, dt_s)
    n_samples = max(1, math.ceil(duration_s * rate_hz))
    _check_work(section, speed, rate_hz, dt_s, n_samples * n_sub, pantograph)

    B, P = set_force.shape
    if pantograph:
        start = _starts(preparation, scenarios, trains, set_force, x0 - distances)
    else:  # the bare TCUD shape, the pantographs far outside the wire: never in contact
        start = _Starts(np.zeros((B, mesh.n_nodes, 3)), np.zeros((B, P, 3)), np.zeros((B, P)), np.full((B, P), -1e6))
        set_force, speed = np.zeros((B, P)), np.zeros(B)
    bm = BatchModel.build(mesh, inst_shape, pantographs=trains, frame_rest=start.frame_rest_m, x_start=start.x_start,
                          speed=speed, set_force=set_force,
                          device=device, precision=precision, alpha=c.rayleigh_alpha_per_s if damping else 0.0,
                          beta=beta, axial_damping=axial_damping)
    U0 = start.U
    for b in opt.poison:
        U0[b] = np.nan
    if opt.start_state is not None:
        U0 = opt.start_state[0]
    state = bm.initial_state(U0, start.y)
    if opt.start_state is not None:
        state.v.assign(wp.array(opt.start_state[1], dtype=bm.vec3, device=device))
    if opt.kernel is None and opt.block_dim is None and opt.parts is None and opt.measure and wp.get_device(device).is_cuda:
        layout = choose_layout(bm, state, dt_s, n_sub, opt.newton_iters)
    else:
        layout = resolve_layout(mesh, B, precision, device, opt.kernel, opt.block_dim, opt.parts, opt.threads)
    solver = ExplicitSolver(bm, layout, opt.newton_iters)

    record = record or {}
    t_engine = time.perf_counter()
    bar = progress_bar(total=round(n_samples * n_sub * dt_s, 3), unit="sim s", desc="simulate") if progress else None
    out = run_batch(solver, state, dt_s, n_sub, n_samples, record=record,
                    on_chunk=None if bar is None else lambda n: bar.update(round(n * n_sub * dt_s, 3)),
                    position_every=max(1, int(round(rate_hz / position_rate_hz))) if record else 0)
    wp.synchronize_device(device)
    engine_wall = time.perf_counter() - t_engine
    if bar is not None:
        bar.close()
    t = (np.arange(n_samples) + 1) * n_sub * dt_s
    runs = _runs(scenarios, out, state.diverged_at.numpy(), set_force, start.frame_rest_m, distances, t, dt_s, n_sub,
                 x0, speed, rate_hz, section, mesh, pantograph)
    return SimulationResult(runs=runs, dt_s=dt_s, dt_limit_s=limit, steps=n_samples * n_sub, rate_hz=rate_hz,
                            wall_s=time.perf_counter() - t_wall, engine_wall_s=engine_wall, device=str(device),
                            precision=precision, section_m=section, support_x_m=mesh.support_x.copy(),
                            span_length_m=c.typical_span_m, dropper_interval_m=c.dropper_interval_m,
                            span_lengths_m=c.span_lengths_in(*section), overlaps_m=c.overlaps_m,
                            positions={b: np.stack(out.positions[b]) + bm.X[b] for b in record},
                            positions_t_s=np.asarray(out.position_t) if record else None,
                            final_u_m=state.u.numpy().astype(np.float64),
                            final_v_m_s=state.v.numpy().astype(np.float64), shapes=inst_shape,
                            final_y_m=state.y.numpy().astype(np.float64),
                            final_yd_m_s=state.yd.numpy().astype(np.float64),
                            kernel=dict(solver.report))
