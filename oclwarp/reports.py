"""Report payloads of the core results (the command line's --json, the validation scripts)."""
from __future__ import annotations

import math


def shape_report(shape) -> dict:
    """The `oclwarp shape --json` payload."""
    mesh, c = shape.mesh, shape.mesh.catenary
    droppers = []
    for k in range(mesh.n_droppers):
        node = mesh.dropper_nodes[k, 0]
        droppers.append({"span": int(mesh.dropper_span[k]), "index": int(mesh.dropper_index[k]),
                         "x_m": float(shape.X[node, 0]),
                         "presag_mm": float((c.chord_height(shape.X[node, 0]) - shape.X[node, 2]) * 1e3),
                         "unstrained_length_m": float(shape.dropper_l0[k])})
    supports = []
    for s, node, arm in zip(mesh.support_index, mesh.support_node, mesh.support_arm):  # each section's
        hinge = mesh.cable_nodes[arm, 0]
        d = shape.X[hinge] - shape.X[node]
        supports.append({"index": int(s) + 1, "x_m": float(shape.X[node, 0]),  # 1-based, like spans
                         "presag_mm": float((c.support_height(int(s)) - shape.X[node, 2]) * 1e3),
                         "steady_arm_angle_deg": math.degrees(math.atan2(d[2], math.hypot(d[0], d[1])))})
    return {"converged": bool(shape.converged), "iterations": shape.iterations,
            "max_residual_N": shape.max_residual_N, "wall_s": shape.wall_s,
            "residual_history_N": shape.residual_history, "droppers": droppers, "supports": supports}


def elasticity_report(points, span: int, force_N: float) -> dict:
    """The `oclwarp elasticity --json` payload."""
    return {"force_N": force_N, "span": span,
            "points": [{"kind": p.kind, "index": p.index, "x_m": p.x_m,
                        "elasticity_mm_per_N": p.elasticity_mm_per_N} for p in points]}


def run_report(res, run) -> dict:
    """The `oclwarp simulate --json` payload of one run: the leading pantograph's set force and
    statistics at the top, every pantograph's in `pantographs` (leading first)."""
    return {"speed_kmh": run.scenario.speed_m_s * 3.6, "set_force_N": run.set_force_N,
            "section_m": list(res.section_m), "dt_s": res.dt_s, "steps": res.steps, "wall_s": res.wall_s,
            "device": res.device, "precision": res.precision, "rate_hz": res.rate_hz,
            "diverged_at_s": run.diverged_at_s, "stats": run.stats,
            "pantographs": [{"distance_m": p.distance_m, "set_force_N": p.set_force_N, "stats": p.stats}
                            for p in run.pantographs],
            "zones": list(run.zone_stats)}
