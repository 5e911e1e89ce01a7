"""The command line: JSON contracts, saved shapes, clear errors (exit 2, no traceback)."""
import json

import numpy as np
import pytest

from oclwarp.cli import main


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_shape_json(capsys, tmp_path):
    out = tmp_path / "s.npz"
    rc, stdout, _ = run(capsys, "shape", "--model", "en50318", "--spans", "3", "--defect", "2:4:-5",
                        "--out", str(out), "--json")
    assert rc == 0
    rep = json.loads(stdout)
    assert rep["converged"] and rep["max_residual_N"] < 1e-6
    assert len(rep["droppers"]) == 27 and len(rep["supports"]) == 4
    d = [x for x in rep["droppers"] if (x["span"], x["index"]) == (2, 4)][0]
    assert d["presag_mm"] == pytest.approx(52.0 + 5.0, abs=0.01)
    assert all(abs(s["presag_mm"]) < 0.01 for s in rep["supports"])
    z = np.load(out)
    assert z["X"].shape[1] == 3 and z["dropper_l0"].size == 27
    assert list(tmp_path.iterdir()) == [out]  # nothing half-written left beside it


def test_elasticity_json(capsys):
    rc, stdout, _ = run(capsys, "elasticity", "--spans", "3", "--span", "2", "--force", "50", "--json")
    rep = json.loads(stdout)
    assert rc == 0 and rep["force_N"] == 50
    kinds = [p["kind"] for p in rep["points"]]
    assert kinds == ["support"] + ["dropper"] * 9 + ["support"]
    assert [p["index"] for p in rep["points"]][1:10] == list(range(1, 10))


@pytest.mark.parametrize("argv,needle", [
    (["shape", "--defect", "5:12:-3"], "dropper"),
    (["shape", "--spans", "0"], "--spans 0"),
    (["shape", "--defect", "5:5:-10"], "dropper 5 of span 5"),
    (["elasticity", "--span", "40"], "--span"),
    (["shape", "--model", "missing.toml"], "missing.toml"),
])
def test_bad_input_is_a_clear_error(capsys, argv, needle):
    rc, stdout, err = run(capsys, *argv)
    assert rc == 2 and stdout == ""
    assert needle in err and "Traceback" not in err


def test_simulate_json_and_npz(capsys, tmp_path):
    out = tmp_path / "run.npz"
    rc, stdout, _ = run(capsys, "simulate", "--spans", "2", "--speed", "320", "--device", "cpu",
                        "--out", str(out), "--json")
    assert rc == 0
    rep = json.loads(stdout)
    assert rep["speed_kmh"] == pytest.approx(320.0)
    assert rep["set_force_N"] == pytest.approx(0.00097 * 320**2 + 70)
    assert rep["section_m"] == [0.0, 110.0] and rep["steps"] > 10000 and rep["device"] == "cpu"
    assert set(rep["stats"]) == {"mean_N", "std_N", "max_N", "min_N", "stat_max_N", "stat_min_N",
                                 "contact_loss_pct", "max_uplift_mm"}
    assert 80.0 < rep["stats"]["mean_N"] < 169.3
    z = np.load(out)
    assert z["contact_force_N"].shape == z["t_s"].shape == z["x_m"].shape
    assert z["uplift_support_m"].shape == (z["t_s"].size, 3)
    assert np.median(np.diff(z["t_s"])) <= 1e-3 * (1 + 1e-9)  # >= 1 kHz


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--speed", "900", "--device", "cpu"], "speed"),
    (["simulate", "--speed", "300", "--device", "cpu", "--dt", "0.01"], "stability limit"),
    (["simulate", "--speed", "300", "--device", "gpu"], "--device"),
    (["montecarlo", "--samples", "4", "--workers", "0", "--device", "cpu"], "--workers 0 is out of range"),
    (["montecarlo", "--samples", "4", "--batch", "0", "--device", "cpu"], "--batch 0 is out of range"),
    (["montecarlo", "--samples", "4", "--dz-mm", "uniform:-200:0", "--device", "cpu"], "allowed -100 .. 100 mm"),
])
def test_simulate_bad_input(capsys, argv, needle):
    rc, stdout, err = run(capsys, *argv)
    assert rc == 2 and stdout == "" and needle in err


def test_simulate_writes_a_rerun_recording(capsys, tmp_path):
    pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    rrd = tmp_path / "run.rrd"
    rc, stdout, _ = run(capsys, "simulate", "--spans", "2", "--speed", "250", "--device", "cpu", "--defect", "1:1:-5",
                        "--rerun", str(rrd), "--json")
    assert rc == 0 and json.loads(stdout)["stats"]["max_N"] > 0
    assert rrd.stat().st_size > 100_000


def test_progress_bar_on_a_terminal_only(monkeypatch):
    """simulate's bar (simulated seconds, rate, time left) goes to a terminal's stderr, and is
    silent where stderr is a file or a pipe."""
    import io
    import sys

    from oclwarp.model import load_model
    from oclwarp.simulate import Scenario, simulate

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    m = load_model("en50318", 3)
    for stream, shown in ((Terminal(), True), (io.StringIO(), False)):
        monkeypatch.setattr(sys, "stderr", stream)
        simulate(m, [Scenario(80.0)], device="cpu", duration_s=0.6, section_m=(27.5, 137.5), progress=True)
        assert ("sim s" in stream.getvalue()) == shown


def test_a_saved_shape_runs_in_simulate(capsys, tmp_path):
    """shape --out writes what simulate --shape reads: the same run as solving it afresh."""
    shape = tmp_path / "s.npz"
    rc, _, _ = run(capsys, "shape", "--spans", "3", "--defect", "2:4:-3", "--out", str(shape))
    assert rc == 0
    args = ["simulate", "--spans", "3", "--speed", "250", "--device", "cpu", "--json"]
    rc, a, _ = run(capsys, *args, "--shape", str(shape))
    rc2, b, _ = run(capsys, *args, "--defect", "2:4:-3")
    assert rc == rc2 == 0 and json.loads(a)["stats"] == json.loads(b)["stats"]
    rc, _, err = run(capsys, *args, "--shape", str(shape), "--defect", "2:5:-3")
    assert rc == 2 and "give one or the other" in err
    rc, _, err = run(capsys, "simulate", "--spans", "4", "--speed", "250", "--shape", str(shape))
    assert rc == 2 and "not the model's" in err


def test_a_stitched_line_through_shape_elasticity_and_a_recording(capsys, tmp_path):
    """The stitch droppers are droppers of their span (numbered by x), the stitch wires are in
    the recording; a defect on a stitch dropper builds."""
    rc, stdout, _ = run(capsys, "shape", "--model", "stitched", "--spans", "3", "--defect", "2:1:5", "--json")
    rep = json.loads(stdout)
    assert rc == 0 and rep["converged"] and len([d for d in rep["droppers"] if d["span"] == 2]) == 10
    rc, stdout, _ = run(capsys, "elasticity", "--model", "stitched", "--spans", "3", "--span", "2", "--json")
    kinds = [p["kind"] for p in json.loads(stdout)["points"]]
    assert rc == 0 and kinds == ["support"] + ["dropper"] * 10 + ["support"]
    pytest.importorskip("rerun", reason="the recording needs rerun-sdk")
    import rerun as rr

    rrd = tmp_path / "run.rrd"
    rc, _, _ = run(capsys, "simulate", "--model", "stitched", "--spans", "2", "--speed", "250", "--device", "cpu",
                   "--rerun", str(rrd), "--json")
    assert rc == 0
    paths = {ch.entity_path for ch in rr.chunk.RrdReader(rrd).stream().to_chunks()}
    assert "/ocl/stitch_wires" in paths and "/ocl/droppers" in paths
