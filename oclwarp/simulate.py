"""One call from model and scenarios to contact-force results: `simulate(model, scenarios)`.

Each scenario is one instance of the batch: its own defects (hence TCUD shape), speed, set
force and pantograph. The pantograph starts at rest in static contact `lead_spans` spans ahead
of the analysis section and runs at constant speed until just past it. The steps: TCUD shapes,
static starts, the time step, the batch on the engine (`engine.run_batch`), the runs.
"""
from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import analysis
from .engine import BatchModel, BatchState, EngineOptions, ExplicitSolver, choose_layout, run_batch, stable_step
from .mesh import Mesh, build_mesh
from .model import Model, ModelError
from .pool import map_in_pool, progress_bar
from .results import Run, Scenario, SimulationResult, defect_key, run_plan
from .statics import StaticStart, start_key, static_contact
from .tcud import HealthyLine, solve_shape

__all__ = ["Scenario", "Run", "SimulationResult", "EngineOptions", "simulate", "default_device"]

log = logging.getLogger("oclwarp.simulate")

SAFETY = 0.9  # fraction of the critical step


def default_device() -> str:
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


@dataclass
class _Starts:
    """Every instance's start: wire displacements, pantograph state, k1's rest, start position."""

    U: np.ndarray  # (B, n, 3)
    y: np.ndarray  # (B, 3)
    frame_rest_m: np.ndarray  # (B,)
    x_start: np.ndarray  # (B,)


def _shapes(model: Model, mesh: Mesh, scenarios, cache: dict, workers) -> list:
    """The TCUD shape of every instance, solving each distinct defect set once (in `cache`);
    several lines with defects as corrections of the healthy one (`tcud.HealthyLine`)."""
    keys = [defect_key(s.defects) for s in scenarios]
    todo = list(dict.fromkeys(k for k in keys if k not in cache))
    if () not in cache and (() in todo or len(todo) >= HEALTHY_FIRST):
        cache[()] = solve_shape(model, mesh=mesh)
        todo = [k for k in todo if k != ()]
    healthy = HealthyLine(cache[()]) if () in cache and todo else None
    cache.update(zip(todo, map_in_pool(functools.partial(solve_shape, model, mesh=mesh, healthy=healthy), todo,
                                       workers)))
    return [cache[k] for k in keys]


HEALTHY_FIRST = 3  # lines with defects from which the healthy line is solved first, to correct it


def _static_contact_job(job) -> StaticStart:
    return static_contact(*job)


def _starts(mesh: Mesh, scenarios, shapes: dict, pantos, set_force, x0, cache: dict, workers) -> _Starts:
    """Static contact at x0 of every instance, each distinct (defects, force, pantograph) once."""
    B = len(scenarios)
    out = _Starts(np.zeros((B, mesh.n_nodes, 3)), np.zeros((B, 3)), np.zeros(B), np.full(B, x0))
    keys = [start_key(s.defects, set_force[b], pantos[b]) for b, s in enumerate(scenarios)]
    todo = [k for k in dict.fromkeys(keys) if k not in cache]
    jobs = [(shapes[k[0]], x0, k[1], k[2]) for k in todo]
    cache.update(zip(todo, map_in_pool(_static_contact_job, jobs, workers)))
    for b, k in enumerate(keys):
        out.U[b], out.y[b], out.frame_rest_m[b] = cache[k].U, cache[k].y, cache[k].frame_rest_m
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
        raise ModelError(f"dt {dt_s:.3e} s is above the stability limit {limit:.3e} s "
                         f"({SAFETY:g} x critical step, omega_max {omega:.0f} rad/s)")
    n_sub = max(1, round(1.0 / (rate_hz * dt_s)))
    return dt_s, n_sub, 1.0 / (n_sub * dt_s), limit


def _runs(scenarios, out, diverged, set_force, frame_rest, t, dt_s, n_sub, x0, speed, rate_hz, section, mesh,
          pantograph) -> list:
    """One Run per instance; a diverged instance's samples from its divergence on are NaN."""
    runs = []
    for b, s in enumerate(scenarios):
        f, x, head, frame, up = (out.samples[k][b] for k in ("force", "x", "head", "frame", "uplift"))
        frame = frame - frame_rest[b]  # from where k1 is unloaded
        div = None
        if diverged[b] >= 0:
            div = diverged[b] * dt_s
            k = max(0, diverged[b] // n_sub - 1)
            for arr in (f, x, head, frame, up):
                arr[k:] = np.nan
            log.warning("instance %d diverged at t = %.4f s (x = %.1f m); the others carry on",
                        b, div, x0 + speed[b] * div)
        stats = None
        if pantograph and div is None:
            try:
                stats = analysis.contact_stats(t, x, f, rate_hz, section, up, mesh.support_x)
            except ValueError as exc:
                log.warning("instance %d: %s", b, exc)
        runs.append(Run(s, float(set_force[b]), t, x, f, head, frame, up, div, stats))
    return runs


def simulate(model: Model, scenarios, *, device: str | None = None, precision: int = 64, dt_s: float | None = None,
             section_m: tuple | None = None, lead_spans: float = 3.0, duration_s: float | None = None,
             rate_hz: float = 1000.0, pantograph: bool = True, damping: bool = True, axial_damping: bool = False,
             record: dict | None = None, position_rate_hz: float = 50.0, shapes: dict | None = None,
             starts: dict | None = None, workers: int | None = None,
             engine: EngineOptions | None = None, progress: bool = False) -> SimulationResult:
    """Run a batch of scenarios (one instance each) on one model.

    axial_damping: stiffness damping on the cables' whole tangent, as the implicit reference has
    it (a smaller stable step); by default on its transverse part only (docs/model.md).
    record: {instance: True} to keep node positions of those instances at `position_rate_hz`.
    shapes: cache {defects tuple: Shape} reused across calls; starts: cache {start_key: StaticStart}.
    workers: processes for the host preparation (default: all cores; 1 keeps it in-process).
    engine: the engine's knobs and test hooks (EngineOptions). progress: a bar on stderr of the
    simulated seconds, their rate and the time left (where stderr is a terminal)."""
    t_wall = time.perf_counter()
    opt = EngineOptions() if engine is None else engine
    scenarios = list(scenarios)
    if not scenarios:
        raise ModelError("no scenarios: give at least one")
    for s in scenarios:
        s.check(model)
    if dt_s is not None and not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ModelError(f"dt_s (--dt) {dt_s!r} is out of range: allowed > 0 s, up to the stability limit")
    if not 500.0 <= rate_hz <= 20000.0:
        raise ModelError(f"rate_hz (--rate) {rate_hz:g} is out of range: allowed 500 .. 20000 (>= 1 kHz recommended)")
    device = default_device() if device is None else device
    c = model.catenary
    mesh = build_mesh(c)
    shapes = {} if shapes is None else shapes
    inst_shape = _shapes(model, mesh, scenarios, shapes, workers)
    pantos = [s.pantograph or model.pantograph for s in scenarios]
    set_force = np.array([p.set_force_N(s.speed_m_s) if s.set_force_N is None else s.set_force_N
                          for s, p in zip(scenarios, pantos)])
    speed = np.array([s.speed_m_s for s in scenarios])
    section, x0, duration_s = run_plan(c, speed.min(), section_m, lead_spans, duration_s)
    beta = c.rayleigh_beta_s if damping else 0.0
    dt_s, n_sub, rate_hz, limit = _time_step(mesh, inst_shape[0], pantos, beta, axial_damping, rate_hz, dt_s)
    n_samples = max(1, math.ceil(duration_s * rate_hz))

    B = len(scenarios)
    if pantograph:
        start = _starts(mesh, scenarios, shapes, pantos, set_force, x0, {} if starts is None else starts, workers)
    else:  # the bare TCUD shape, the pantograph far outside the wire: never in contact
        start = _Starts(np.zeros((B, mesh.n_nodes, 3)), np.zeros((B, 3)), np.zeros(B), np.full(B, -1e6))
        set_force, speed = np.zeros(B), np.zeros(B)
    bm = BatchModel.build(mesh, inst_shape, pantographs=pantos, frame_rest=start.frame_rest_m, x_start=start.x_start,
                          speed=speed, set_force=set_force,
                          device=device, precision=precision, alpha=c.rayleigh_alpha_per_s if damping else 0.0,
                          beta=beta, axial_damping=axial_damping)
    U0 = start.U
    for b in opt.poison:
        U0[b] = np.nan
    if opt.start_state is not None:
        U0 = opt.start_state[0]
    state = BatchState.initial(bm, U0, start.y)
    if opt.start_state is not None:
        state.v.assign(wp.array(opt.start_state[1], dtype=bm.vec3, device=device))
    kernel, block_dim, parts = opt.kernel, opt.block_dim, opt.parts
    if kernel is None and block_dim is None and parts is None and opt.measure and wp.get_device(device).is_cuda:
        best = choose_layout(bm, state, dt_s, n_sub, opt.newton_iters)
        kernel, block_dim, parts = best["kernel"], best["block_dim"] or None, best["parts"] or None
    solver = ExplicitSolver(bm, opt.newton_iters, kernel, block_dim, parts)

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
    runs = _runs(scenarios, out, state.diverged_at.numpy(), set_force, start.frame_rest_m, t, dt_s, n_sub, x0, speed,
                 rate_hz, section, mesh, pantograph)
    return SimulationResult(runs=runs, dt_s=dt_s, dt_limit_s=limit, steps=n_samples * n_sub, rate_hz=rate_hz,
                            wall_s=time.perf_counter() - t_wall, engine_wall_s=engine_wall, device=str(device),
                            precision=precision, section_m=section, support_x_m=mesh.support_x.copy(),
                            span_length_m=c.span_length_m, dropper_interval_m=c.dropper_interval_m,
                            positions={b: np.stack(out.positions[b]) + bm.X[b] for b in record},
                            positions_t_s=np.asarray(out.position_t) if record else None,
                            final_u_m=state.u.numpy().astype(np.float64),
                            final_v_m_s=state.v.numpy().astype(np.float64), shapes=inst_shape,
                            final_y_m=state.y.numpy().astype(np.float64),
                            final_yd_m_s=state.yd.numpy().astype(np.float64),
                            kernel=dict(solver.layout))
