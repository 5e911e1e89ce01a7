"""Pictures: the rerun recording read back with rerun's own reader; pyvista PNG size and content.
No display and no network needed (rerun analytics off, pyvista off-screen)."""
import os
from collections import Counter

import numpy as np
import pytest

os.environ["RERUN_ANALYTICS"] = "off"

from oclwarp.model import Defect, load_model  # noqa: E402
from oclwarp.simulate import Scenario, simulate  # noqa: E402

from helpers import shape_of  # noqa: E402


@pytest.fixture(scope="module")
def recorded():
    m = load_model("en50318", 3)
    sc = [Scenario(320 / 3.6, (Defect(2, 1, -0.005),)), Scenario(320 / 3.6)]
    return simulate(m, sc, device="cpu", duration_s=0.3, section_m=(27.5, 137.5), record={0: True, 1: True})


def test_rerun_recording_holds_entities_and_samples(recorded, tmp_path):
    rr = pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    from oclwarp.viz.rerun_log import log_run

    path = tmp_path / "run.rrd"
    info = log_run(recorded, [0, 1], path)
    assert info["bytes"] == path.stat().st_size > 0
    rows = Counter()
    for ch in rr.chunk.RrdReader(path).stream().to_chunks():
        rows[ch.entity_path] += ch.num_rows
    n_samples = recorded.runs[0].t_s.size
    n_snap = len(recorded.positions_t_s)
    for p in ("instance_0/", "instance_1/"):
        for e in ("ocl/contact_wire", "ocl/messenger", "ocl/droppers", "ocl/steady_arms", "ocl/pantograph_head"):
            assert rows[f"/{p}{e}"] == n_snap
        assert rows[f"/{p}force/raw"] == rows[f"/{p}force/filtered_20Hz"] == n_samples
        assert rows[f"/{p}pantograph/head_height_mm"] == n_samples
        assert sum(1 for k in rows if k.startswith(f"/{p}uplift/")) == 4
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_shape_png_shows_the_wires(tmp_path):
    pytest.importorskip("pyvista", reason="the render needs pyvista")
    from PIL import Image

    from oclwarp.viz.static import render_shape

    shape = shape_of("en50318", 3, (Defect(2, 1, -0.005),))
    path = tmp_path / "shape.png"
    render_shape(shape, path, window_size=(800, 500), healthy=shape_of("en50318", 3))
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert img.shape == (500, 800, 3)
    top = img[:250]
    orange = (np.abs(top - [230, 120, 30]).sum(axis=2) < 60).sum()  # contact wire
    blue = (np.abs(top - [70, 130, 220]).sum(axis=2) < 60).sum()  # messenger
    red = (np.abs(img - [230, 30, 30]).sum(axis=2) < 60).sum()  # the defective dropper
    assert orange > 100 and blue > 100 and red > 20
    assert (np.abs(img - 255).sum(axis=2) > 30).mean() < 0.5  # mostly background


def test_analysis_pngs(tmp_path):
    pytest.importorskip("matplotlib", reason="the pictures need matplotlib")
    from oclwarp.analysis.trace import analyse_trace, load_trace
    from oclwarp.model import load_model
    from oclwarp.viz.plots import analysis_pngs

    x = np.arange(0, 440, 320 / 3.6 / 1000)
    t = np.arange(x.size) / 1000.0
    f = 150 + 30 * np.cos(2 * np.pi * x / 55) + 8 * np.cos(2 * np.pi * (x % 55 - 4.5) / 5.75)
    f += 20 * np.exp(-0.5 * ((x - 250) / 1.5) ** 2)
    npz = tmp_path / "trace.npz"
    np.savez(npz, t_s=t, x_m=x, contact_force_N=f, speed_kmh=320.0)
    result = analyse_trace(load_trace(str(npz)), geometry=load_model("en50318").catenary)
    analysis_pngs(tmp_path / "png", result)
    rep = result.report()
    assert rep["detector"]["flagged"] and abs(rep["detector"]["location_m"] - 250) < 5.75
    for name in ("force.png", "psd.png", "spwvd.png"):
        assert (tmp_path / "png" / name).stat().st_size > 10_000


def test_any_run_npz_becomes_a_recording(tmp_path):
    rr = pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    from oclwarp.viz.rerun_log import log_trace_npz

    t = np.arange(2000) / 1000.0
    npz = tmp_path / "trace.npz"
    np.savez(npz, t_s=t, x_m=88.9 * t, contact_force_N=150 + 20 * np.sin(10 * t))
    info = log_trace_npz(npz, tmp_path / "trace.rrd")
    rows = Counter()
    for ch in rr.chunk.RrdReader(info["path"]).stream().to_chunks():
        rows[ch.entity_path] += ch.num_rows
    assert rows["/force/raw"] == rows["/force/filtered_20Hz"] == rows["/pantograph/position_m"] == 2000


def test_view_of_a_run_writes_nothing_beside_it_and_listens_on_this_machine(tmp_path, monkeypatch, capsys):
    """`oclwarp view run.npz` records to a temporary file (a run.rrd beside the run stays as it
    was) and starts the viewer bound to 127.0.0.1 unless --bind says otherwise (then it warns)."""
    from oclwarp.cli import main

    t = np.arange(400) / 1000.0
    run = tmp_path / "run.npz"
    np.savez(run, t_s=t, x_m=10 + 80 * t, contact_force_N=150 + 10 * np.sin(40 * t))
    beside = tmp_path / "run.rrd"
    beside.write_bytes(b"RRF2 an earlier recording")
    calls = []
    import oclwarp.viz.rerun_log as rl

    def viewer(cmd):
        calls.append((cmd, os.path.getsize(cmd[-3])))
        return 0, False

    monkeypatch.setattr(rl, "_run_viewer", viewer)
    assert main(["view", str(run)]) == 0
    cmd, size = calls[-1]
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and size > 1000
    assert not cmd[-3].startswith(str(tmp_path)) and not os.path.exists(cmd[-3])  # temporary, removed
    assert beside.read_bytes() == b"RRF2 an earlier recording"
    assert "warning" not in capsys.readouterr().err
    assert main(["view", str(run), "--bind", "0.0.0.0"]) == 0
    assert calls[-1][0][calls[-1][0].index("--bind") + 1] == "0.0.0.0"
    assert "warning: the viewer's servers listen on 0.0.0.0" in capsys.readouterr().err


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _processes_with(text: str) -> list:
    import os

    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd:
            out.append((pid, cmd))
    return out


def test_view_stops_its_servers_on_a_signal_and_a_server_that_cannot_start_is_an_error(tmp_path):
    """`oclwarp view run.npz` serves the run's traces from a temporary recording; a second view
    cannot take the ports (exit 2, its reason on stderr); SIGTERM to the first stops every server
    it started and removes the recording (exit 0: a stopped viewer has done its job)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("rerun")
    t = np.arange(400) / 1000.0
    npz = tmp_path / "run.npz"
    np.savez(npz, t_s=t, x_m=10 + 80 * t, contact_force_N=150 + 10 * np.sin(40 * t))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(TMPDIR=str(tmp), PYTHONPATH=os.pathsep.join(sys.path))
    if _listening(9090) or _listening(9876):
        pytest.skip("the viewer's ports are taken on this machine")
    cmd = [sys.executable, "-m", "oclwarp", "view", str(npz)]
    first = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not (_listening(9090) and _listening(9876)) and time.time() - t0 < 60:
            assert first.poll() is None, first.stderr.read()
            time.sleep(0.2)
        assert _listening(9090) and _listening(9876)
        assert len(list(tmp.iterdir())) == 1  # the temporary recording's folder
        second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
        assert second.returncode == 2 and "oclwarp: error: the rerun viewer stopped with status" in second.stderr
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=30) == 0
    finally:
        if first.poll() is None:
            first.kill()
    time.sleep(0.5)
    assert not _listening(9090) and not _listening(9876)
    assert list(tmp.iterdir()) == [] and _processes_with(str(tmp)) == []


def test_pictures_state_their_numbers_as_measured():
    """dz +- sigma to the sigma's first significant digit; the PSD in the units of a spatial
    PSD, marked at the line's own span and dropper interval (not at the nearest peaks); the
    reference trace drawn in force.png where one is given."""
    pytest.importorskip("matplotlib", reason="the pictures need matplotlib")
    from oclwarp.analysis.trace import Trace, analyse_trace
    from oclwarp.model import load_model
    from oclwarp.viz import plots

    assert plots._plus_minus(-0.004904, 0.00013) == "-4.90 ± 0.13"
    assert plots._plus_minus(-0.0056, 0.0012) == "-5.6 ± 1.2"
    assert plots._plus_minus(0.0102, 0.004) == "+10 ± 4"
    x = np.arange(0, 440, 320 / 3.6 / 1000)
    t = np.arange(x.size) / 1000.0
    f = 150 + 30 * np.cos(2 * np.pi * x / 58) + 8 * np.cos(2 * np.pi * x / 6.1)  # peaks off the marks
    tr = Trace(t, x, f, 1000.0, 320 / 3.6)
    drawn = {}
    import matplotlib.axes

    real_axvline = matplotlib.axes.Axes.axvline

    def axvline(ax, x=0, **kw):
        drawn.setdefault(ax, []).append(x)
        return real_axvline(ax, x, **kw)

    plotted = {}
    real_plot = matplotlib.axes.Axes.plot

    def plot(ax, *args, **kw):
        plotted.setdefault(ax, []).append(kw.get("label"))
        return real_plot(ax, *args, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(matplotlib.axes.Axes, "axvline", axvline)
    mp.setattr(matplotlib.axes.Axes, "plot", plot)
    try:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            plots.analysis_pngs(tmp, analyse_trace(tr, tr, geometry=load_model("en50318").catenary))
    finally:
        mp.undo()
    force = [ax for ax in plotted if ax.get_ylabel() == "contact force (N)"]
    assert force and "healthy reference, 0-20 Hz" in plotted[force[0]]  # force.png draws the reference
    psd = [ax for ax in drawn if "PSD" in ax.get_ylabel()]
    assert len(psd) == 1 and psd[0].get_ylabel() == "PSD of the contact force (N² m)"
    assert sorted(drawn[psd[0]]) == pytest.approx(sorted([1 / 55.0, 1 / 5.75]))


def test_identify_png_shows_each_suspect_and_every_candidate_evidence(tmp_path):
    """identify.png: each candidate's bar is what it as the one defect lowers the objective by,
    the found one in red, one the trace does not see in grey; the suspect is marked at its position
    with dz +- sigma and confidence."""
    pytest.importorskip("matplotlib", reason="the pictures need matplotlib")
    import matplotlib.axes

    from oclwarp.identify import FoundDefect, Identification
    from oclwarp.viz import plots

    x = np.arange(100.0, 160.0, 0.1)
    band = 150 + 10 * np.sin(x / 5)
    cands = [{"span": 3, "dropper": d, "x_m": 100 + 5.75 * d, "dz_m": 0.0, "chi2_drop": drop}
             for d, drop in ((2, 3.5), (5, 40.0), (7, 1.0))]
    found = FoundDefect(3, 5, 128.75, -0.005, 0.0011, 40.0, 0.9993, -0.0052)
    res = Identification([found], 88.9, 88.0, 170.0, 5.0, 1.5, 2.2, 500.0, 30.0, 27.0, cands, [], {}, {},
                         (110.0, 165.0), x, band, band, band, unseen=[cands[2]])
    bars, notes = [], []
    real_bar, real_annotate = matplotlib.axes.Axes.bar, matplotlib.axes.Axes.annotate
    mp = pytest.MonkeyPatch()
    mp.setattr(matplotlib.axes.Axes, "bar", lambda ax, xs, h, **kw: bars.append((list(xs), list(h), kw["color"]))
               or real_bar(ax, xs, h, **kw))
    mp.setattr(matplotlib.axes.Axes, "annotate", lambda ax, text, xy, **kw: notes.append((text, xy[0]))
               or real_annotate(ax, text, xy, **kw))
    try:
        path = plots.identification_png(tmp_path, res, load_model("en50318").catenary)
    finally:
        mp.undo()
    assert path.stat().st_size > 0
    (xs, heights, colors), = bars
    assert heights == pytest.approx([3.5, 40.0, 1.0]) and colors == ["C0", "C3", "0.75"]  # grey: unseen
    assert notes == [("3:5\n-5.0 ± 1.1 mm\n99.9 %", 128.75)]
