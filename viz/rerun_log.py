"""rerun recordings of a run: 3-D wire motion with the force traces on one timeline.

Entity tree of instance k (prefix "instance_k/" when several instances are logged):
  ocl/contact_wire, ocl/messenger, ocl/droppers, ocl/steady_arms   LineStrips3D per snapshot
  ocl/pantograph_head, ocl/contact_point                           Points3D per snapshot
  force/raw, force/filtered_20Hz                                   Scalars (N)
  pantograph/head_height_mm                                        Scalars (mm above H)
  uplift/support_<s>                                               Scalars (mm)
A train's pantograph q (1: the leading one) has its own head, contact point and traces, one
level down: ocl/pantograph_<q>/head, ocl/pantograph_<q>/contact_point, force/pantograph_<q>/raw,
force/pantograph_<q>/filtered_20Hz, pantograph/pantograph_<q>/head_height_mm.
Motion is shown exaggerated: every node is drawn at its TCUD position plus `exaggeration`
times its displacement, so millimetres on a 55 m span become visible. Everything is sent with
`send_columns`: one call per entity, not one per sample.
"""
from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import numpy as np

from oclwarp.mesh import STITCH_WIRE

CONTACT_WIRE_COLOR = (230, 120, 30)
MESSENGER_COLOR = (70, 130, 220)
DROPPER_COLOR = (160, 160, 160)
DEFECT_COLOR = (230, 30, 30)
ARM_COLOR = (40, 170, 80)


def _rr():
    os.environ.setdefault("RERUN_ANALYTICS", "off")  # no network from a logger
    import rerun as rr

    return rr


def blueprint(prefixes):
    import rerun.blueprint as rrb

    views = []
    for p in prefixes:
        views.append(rrb.Horizontal(
            rrb.Spatial3DView(origin=f"{p}ocl", name=f"{p or 'line'} (exaggerated motion)"),
            rrb.Vertical(rrb.TimeSeriesView(origin=f"{p}force", name="contact force (N)"),
                         rrb.TimeSeriesView(origin=f"{p}pantograph", name="head height (mm)"),
                         rrb.TimeSeriesView(origin=f"{p}uplift", name="steady-arm uplift (mm)")),
            column_shares=[3, 2]))
    return rrb.Blueprint(rrb.Vertical(*views) if len(views) > 1 else views[0], collapse_panels=True)


def _strips(P, pairs):
    """(snapshots, n, 3) positions -> per snapshot, one 2-point strip per node pair."""
    return P[:, pairs]  # (snapshots, m, 2, 3)


def log_instance(rec, res, b, shape, prefix="", exaggeration=20.0):
    rr = _rr()
    from oclwarp.analysis import lowpass

    run = res.runs[b]
    mesh = shape.mesh
    H = mesh.catenary.contact_wire_height_m
    if b not in res.positions:
        raise ValueError(f"instance {b} has no recorded node positions (simulate(..., record={{{b}: True}}))")
    P = res.positions[b]  # (snapshots, n, 3)
    X = shape.X
    D = X[None] + exaggeration * (P - X[None])
    ts = rr.TimeColumn("time", duration=res.positions_t_s)
    ns = len(res.positions_t_s)
    cw = mesh.contact_wire_nodes
    several = len(mesh.contact_wires) > 1  # a line of tension sections: each section's wires apart
    for k, (cwk, msk) in enumerate(zip(mesh.contact_wires, mesh.messengers)):
        where = f"{prefix}ocl/section_{k + 1}/" if several else f"{prefix}ocl/"
        for name, nodes, color in (("contact_wire", cwk, CONTACT_WIRE_COLOR), ("messenger", msk, MESSENGER_COLOR)):
            cols = rr.LineStrips3D.columns(strips=list(D[:, nodes]), colors=[color] * ns, radii=[0.02] * ns)
            rec.send_columns(f"{where}{name}", indexes=[ts], columns=cols)
    defective = {(d.span, d.dropper) for d in run.scenario.defects}
    dcol = [DEFECT_COLOR if (s, i) in defective else DROPPER_COLOR
            for s, i in zip(mesh.dropper_span, mesh.dropper_index)]
    arms = mesh.cable_nodes[mesh.support_arm]
    stitch = mesh.cable_nodes[mesh.cable_group == STITCH_WIRE]
    for name, pairs, colors in (("droppers", mesh.dropper_nodes, dcol), ("steady_arms", arms, [ARM_COLOR] * len(arms)),
                                ("stitch_wires", stitch, [MESSENGER_COLOR] * len(stitch))):
        if not len(pairs):
            continue
        S = _strips(D, pairs)
        m = len(pairs)
        cols = rr.LineStrips3D.columns(strips=list(S.reshape(ns * m, 2, 3)), colors=list(colors) * ns,
                                       radii=[0.01] * (ns * m)).partition([m] * ns)
        rec.send_columns(f"{prefix}ocl/{name}", indexes=[ts], columns=cols)

    t = run.t_s
    k = np.clip(np.searchsorted(t, res.positions_t_s), 0, t.size - 1)
    tt = rr.TimeColumn("time", duration=t)
    series = {}
    train = run.pantographs
    for q, panto in enumerate(train):
        # each pantograph's head and contact point at each snapshot (exaggerated like the wire)
        xp, head = panto.x_m[k], panto.head_m[k]
        under = [mesh.working_wire(x, X) if several else cw for x in xp]  # the wire the head is on
        z_shape = np.array([np.interp(x, mesh.X_design[w, 0], X[w, 2]) for x, w in zip(xp, under)])
        y_wire = np.array([np.interp(x, mesh.X_design[w, 0], X[w, 1]) for x, w in zip(xp, under)])
        z_wire = np.array([np.interp(x, mesh.X_design[w, 0], Pi[w, 2]) for x, w, Pi in zip(xp, under, P)])
        z_head = H + head
        one = len(train) == 1
        for name, z, color, r in (("pantograph_head" if one else f"pantograph_{q + 1}/head", z_head, (20, 20, 20), 0.08),
                                  ("contact_point" if one else f"pantograph_{q + 1}/contact_point", z_wire,
                                   (250, 200, 0), 0.05)):
            pts = np.stack([xp, y_wire, z_shape + exaggeration * (z - z_shape)], axis=1)
            cols = rr.Points3D.columns(positions=pts, colors=[color] * ns, radii=[r] * ns)
            rec.send_columns(f"{prefix}ocl/{name}", indexes=[ts], columns=cols)
        # its time series on the same timeline, at the sample rate
        f = panto.contact_force_N
        ok = np.isfinite(f)
        sub = "" if one else f"pantograph_{q + 1}/"
        series.update({f"force/{sub}raw": f,
                       f"force/{sub}filtered_20Hz": np.where(ok, lowpass(np.where(ok, f, 0.0), res.rate_hz), np.nan),
                       f"pantograph/{sub}head_height_mm": 1e3 * panto.head_m})
    for s, sx in enumerate(res.support_x_m):
        series[f"uplift/support_{s:02d}_x{sx:.0f}m"] = 1e3 * run.uplift_support_m[:, s]
    if run.wire_force_N is not None:  # each tension section's share of the leading pantograph's force
        series.update({f"force/section_{w + 1}": f for w, f in enumerate(run.wire_force_N)})
        # every overlap marked along the track, under the wires
        strips = [[[a, 0.0, H - 0.5], [b, 0.0, H - 0.5]] for a, b in mesh.catenary.overlaps_m]
        rec.log(f"{prefix}ocl/overlaps", rr.LineStrips3D(strips, colors=[(200, 40, 40)] * len(strips),
                                                         radii=[0.1] * len(strips)), static=True)
    for path, y in series.items():
        rec.send_columns(f"{prefix}{path}", indexes=[tt], columns=rr.Scalars.columns(scalars=y))


@contextlib.contextmanager
def _recording(path, default_blueprint=None):
    """A recording stream saving to a temporary sibling of `path`, moved into place on success."""
    rr = _rr()
    from oclwarp.io import atomic_path

    path = Path(path)
    fd, tmp = atomic_path(path)
    os.close(fd)
    try:
        rec = rr.RecordingStream("oclwarp")
        rec.save(tmp, default_blueprint=default_blueprint)
        yield rec
        rec.flush()
        rec.disconnect()
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def log_run(res, instances, path, shapes=None, exaggeration=20.0) -> dict:
    """Write a recording of one or several instances (side by side) to `path`, atomically.
    shapes: {instance: Shape}; the run's own shapes when not given."""
    instances = [instances] if np.isscalar(instances) else list(instances)
    shapes = res.shapes if shapes is None else shapes
    t0 = time.perf_counter()
    prefixes = [f"instance_{b}/" if len(instances) > 1 else "" for b in instances]
    with _recording(path, blueprint(prefixes)) as rec:
        for b, p in zip(instances, prefixes):
            log_instance(rec, res, b, shapes[b], prefix=p, exaggeration=exaggeration)
    return {"path": str(path), "bytes": Path(path).stat().st_size, "log_s": time.perf_counter() - t0}


def log_trace_npz(npz_path, rrd_path) -> dict:
    """A recording of the force traces of any run .npz (t_s, x_m, contact_force_N; a train's
    run file: every pantograph's, under pantograph_<q>/)."""
    rr = _rr()
    from oclwarp.analysis import lowpass

    z = np.load(npz_path)
    t = z["t_s"]
    n_panto = int(np.size(z["pantograph_distance_m"])) if "pantograph_distance_m" in z else 1
    F = z["contact_force_N"].reshape(-1, n_panto, t.size)  # (instances, pantographs, samples)
    X = z["x_m"].reshape(F.shape)
    rate = 1.0 / float(np.median(np.diff(t)))
    tt = rr.TimeColumn("time", duration=t)
    with _recording(rrd_path) as rec:
        for b in range(F.shape[0]):
            for q in range(n_panto):
                p = (f"instance_{b}/" if len(F) > 1 else "") + (f"pantograph_{q + 1}/" if n_panto > 1 else "")
                series = {"force/raw": F[b, q], "force/filtered_20Hz": lowpass(F[b, q], rate),
                          "pantograph/position_m": X[b, q]}
                for name, y in series.items():
                    rec.send_columns(f"{p}{name}", indexes=[tt], columns=rr.Scalars.columns(scalars=y))
    return {"path": str(rrd_path), "bytes": Path(rrd_path).stat().st_size}


RRD_MAGIC = (b"RRF0", b"RRF1", b"RRF2")  # the first bytes of a rerun recording


def view(path, serve=False, bind="127.0.0.1") -> None:
    """Open a recording (.rrd), or a run's force traces (.npz, recorded to a temporary file
    that is removed afterwards: nothing beside the run is written), in the rerun viewer; where
    no display exists, serve it to a browser. bind: the address its servers listen on, this
    machine alone unless another is given on purpose."""
    import sys
    import tempfile

    from oclwarp.analysis.trace import load_trace
    from oclwarp.errors import InputFileError, OclwarpError

    p = Path(path)
    if not p.is_file():
        raise InputFileError(f"{path}: no such file")
    if p.suffix not in (".rrd", ".npz"):
        raise InputFileError(f"{path}: allowed a rerun recording (.rrd) or a run (.npz)")
    if p.suffix == ".rrd":
        with open(p, "rb") as fh:
            if fh.read(4) not in RRD_MAGIC:
                raise InputFileError(f"{path}: not a rerun recording (it does not start with a rerun header)")
    if bind not in ("127.0.0.1", "localhost", "::1"):
        print(f"warning: the viewer's servers listen on {bind}: other machines on that network can open "
              f"the recording", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="oclwarp-view-") as tmp:
        if p.suffix == ".npz":
            load_trace(str(p))  # its keys and values, checked before anything is recorded
            rrd = Path(tmp) / (p.stem + ".rrd")
            log_trace_npz(p, rrd)
            p = rrd
        headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or sys.platform == "darwin")
        cmd = [sys.executable, "-m", "rerun", str(p), "--bind", bind]
        if serve or headless:
            cmd.insert(3, "--serve-web")
            print(f"serving {path} to a browser on {bind} (rerun --serve-web); Ctrl-C stops", file=sys.stderr)
        rc, stopped = _run_viewer(cmd)
    if rc != 0 and not stopped:
        raise OclwarpError(f"the rerun viewer stopped with status {rc} (a port in use, or {bind} not an address of "
                           f"this machine?): see its lines above")


def _run_viewer(cmd) -> tuple[int, bool]:
    """Run the viewer in its own process group until it ends or this process is told to stop
    (SIGINT, SIGTERM): then the whole group, its servers too, is stopped, and the caller removes
    its temporary recording. Returns the viewer's status and whether a signal stopped it."""
    import signal
    import subprocess

    proc = subprocess.Popen(cmd, start_new_session=True)
    stopped = []

    def stop(signum, frame):
        stopped.append(signum)
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            rc = proc.wait(timeout=None)
        finally:
            if proc.poll() is None:  # a stop that did not take
                os.killpg(proc.pid, signal.SIGKILL)
                rc = proc.wait()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return rc, bool(stopped)
