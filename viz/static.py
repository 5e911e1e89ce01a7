"""pyvista off-screen renders of a TCUD configuration: the whole section and, when the shape has
defects, a close-up of the first defective dropper beside the healthy line (grey)."""
from __future__ import annotations

import io
import os

import numpy as np

from oclwarp.mesh import STITCH_WIRE
from oclwarp.viz.rerun_log import ARM_COLOR, CONTACT_WIRE_COLOR, DEFECT_COLOR, DROPPER_COLOR, MESSENGER_COLOR


CLOSE_UP_EXAGGERATION = 200.0


def _pv():
    import ctypes.util

    # off screen without an X server: VTK's EGL window where the EGL library is present (its
    # default X window would warn of a missing display on every render)
    if not os.environ.get("DISPLAY") and ctypes.util.find_library("EGL"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    return pv


def _segments(pv, P, pairs):
    cells = np.hstack([np.full((len(pairs), 1), 2), pairs]).ravel()
    return pv.PolyData(P, lines=cells)


def _station_mask(mesh) -> np.ndarray:
    """Positions along the wires that sit at a wire end, support or dropper."""
    cw = mesh.contact_wire_nodes
    at = np.isin(cw, np.concatenate([mesh.support_node, mesh.dropper_nodes[:, 0]]))
    at[mesh.contact_wire_start[:-1]] = True  # every wire's ends
    at[mesh.contact_wire_start[1:] - 1] = True
    return at


def _add_line(pl, pv, shape, P, keep=None, color_override=None, width=2.0, defects=(), stations_only=False):
    """Wires, droppers and steady arms of `shape` drawn at positions P; keep: node mask.
    stations_only: the wires through their station nodes alone (a whole section at a glance:
    thousands of sub-pixel segments would render as a dotted line)."""
    mesh = shape.mesh
    keep = np.ones(len(P), bool) if keep is None else keep
    along = _station_mask(mesh) if stations_only else np.ones(mesh.contact_wire_nodes.size, bool)
    start = mesh.contact_wire_start
    for k, (cw, ms) in enumerate(zip(mesh.contact_wires, mesh.messengers)):  # each tension section's wires
        at = along[start[k]:start[k + 1]]
        for nodes, color in ((cw, CONTACT_WIRE_COLOR), (ms, MESSENGER_COLOR)):
            nodes = nodes[at & keep[nodes]]
            if len(nodes) > 1:
                pl.add_mesh(pv.lines_from_points(P[nodes]), color=color_override or color, line_width=width)
    bad = np.array([(s, i) in defects for s, i in zip(mesh.dropper_span, mesh.dropper_index)], bool)
    inside = keep[mesh.dropper_nodes].all(axis=1)
    for sel, color in ((~bad & inside, DROPPER_COLOR), (bad & inside, DEFECT_COLOR)):
        if sel.any():
            pl.add_mesh(_segments(pv, P, mesh.dropper_nodes[sel]), color=color_override or color,
                        line_width=width * (2.5 if color == DEFECT_COLOR else 1.0))
    arms = mesh.cable_nodes[mesh.support_arm]
    arms = arms[keep[arms].all(axis=1)]
    if len(arms):
        pl.add_mesh(_segments(pv, P, arms), color=color_override or ARM_COLOR, line_width=width)
    stitch = mesh.cable_nodes[mesh.cable_group == STITCH_WIRE]
    stitch = stitch[keep[stitch].all(axis=1)]
    if len(stitch):
        pl.add_mesh(_segments(pv, P, stitch), color=color_override or MESSENGER_COLOR, line_width=width)


def _scales(pl, z, length, length_label, height, height_label, x0=0.0) -> None:
    """A scale along the track (length, from x0) and one of height (drawn at its exaggeration)
    beside its start, each with its label alone (no tick numbers to collide with the other's)."""
    common = dict(number_labels=2, show_labels=False, font_size_factor=0.8, tick_length=0)
    pl.add_ruler([x0, 0.0, z], [x0 + length, 0.0, z], title=length_label, **common)
    gap = 0.25 * length
    pl.add_ruler([x0 - gap, 0.0, z], [x0 - gap, 0.0, z + height], title=height_label, **common)


def render_shape(shape, path, window_size=(1600, 900), z_exaggeration=40.0, healthy=None) -> None:
    """Write a PNG (atomically): top, the whole section with heights and stagger exaggerated by
    `z_exaggeration`; bottom (defects only), +-1.5 dropper intervals around the first defect."""
    pv = _pv()
    from oclwarp.io import atomic_write_bytes

    defects = {(d.span, d.dropper) for d in shape.defects}
    rows = 2 if defects else 1
    pl = pv.Plotter(off_screen=True, window_size=list(window_size), shape=(rows, 1))
    pl.set_background("white")
    X = shape.X
    H = shape.mesh.catenary.contact_wire_height_m
    scale = np.array([1.0, z_exaggeration, z_exaggeration])
    base = np.array([0.0, 0.0, H])

    def view(P):
        return (P - base) * scale

    pl.subplot(0, 0)
    _add_line(pl, pv, shape, view(X), defects=defects, stations_only=True)
    pl.add_text(f"{shape.mesh.catenary.spans} spans, heights x{z_exaggeration:g}", font_size=10, color="black")
    # scales: one span along the track, 0.5 m of height (drawn x z_exaggeration) at the start
    c = shape.mesh.catenary
    span = c.typical_span_m
    below = (X[:, 2].min() - H) * z_exaggeration - 0.15 * span
    _scales(pl, below, span, f"{span:g} m", 0.5 * z_exaggeration, "0.5 m")
    pl.view_xz()
    pl.camera.zoom(2.0)
    if defects:
        d = shape.defects[0]
        mesh = shape.mesh
        k = mesh.dropper_element(d.span, d.dropper)
        x0 = X[mesh.dropper_nodes[k, 0], 0]
        near = np.abs(X[:, 0] - x0) <= 1.5 * mesh.catenary.dropper_interval_m
        wire = next(w for w in mesh.contact_wires if mesh.dropper_nodes[k, 0] in w)  # the defect's contact wire
        pl.subplot(1, 0)
        pl.add_text(f"contact wire at dropper {d.dropper} of span {d.span}, dz = {d.dz_m * 1e3:+.1f} mm "
                    f"(heights x{CLOSE_UP_EXAGGERATION:g}; grey: healthy; stubs: droppers)", font_size=10, color="black")
        for sh, color, width in ((healthy, (150, 150, 150), 2.0), (shape, CONTACT_WIRE_COLOR, 3.0)):
            if sh is None:
                continue
            cw = wire[near[wire]]
            P = (sh.X[cw] - np.array([x0, 0.0, H])) * np.array([1.0, 0.0, CLOSE_UP_EXAGGERATION])
            pl.add_mesh(pv.lines_from_points(P), color=color, line_width=width)
            if sh is shape:
                for j, (node, s_, i) in enumerate(zip(mesh.dropper_nodes[:, 0], mesh.dropper_span, mesh.dropper_index)):
                    if near[node]:
                        a = (sh.X[node] - np.array([x0, 0.0, H])) * np.array([1.0, 0.0, CLOSE_UP_EXAGGERATION])
                        bad = (s_, i) in defects
                        pl.add_mesh(pv.Line(a, a + np.array([0, 0, 1.5])), color=DEFECT_COLOR if bad else DROPPER_COLOR,
                                    line_width=5 if bad else 2)
        lowest = min(((sh.X[wire[near[wire]], 2] - H).min()
                      for sh in (healthy, shape) if sh is not None)) * CLOSE_UP_EXAGGERATION
        interval = mesh.catenary.dropper_interval_m
        _scales(pl, lowest - 0.5, interval, f"{interval:g} m", 0.01 * CLOSE_UP_EXAGGERATION, "10 mm",
                x0=-1.5 * interval)
        pl.view_xz()
        pl.reset_camera()
    img = pl.screenshot(return_img=True)
    pl.close()
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
