"""Bad input at the command line: exit 2 and one line naming the value, the option and what is
allowed; nothing written; no traceback. The cases a new user tried (the robustness issue)."""
import numpy as np
import pytest

from oclwarp.cli import main


def _trace(path, **over):
    t = np.arange(400) / 1000.0
    arrays = dict(t_s=t, x_m=10.0 + 80.0 * t, contact_force_N=150.0 + 10 * np.sin(40 * t), speed_kmh=np.array(288.0),
                  span_length_m=np.array(55.0), dropper_interval_m=np.array(5.0))
    arrays.update(over)
    np.savez(path, **arrays)
    return str(path)


def _files(tmp):
    return {tmp / "empty.npz": b"", tmp / "text.txt": b"not an npz\n", tmp / "afile": b"x",
            tmp / "empty.parquet": b"", tmp / "trunc.parquet": b"PAR1\x00\x00"}


CASES = {
    "dt zero": lambda d: ["simulate", "--speed", "300", "--dt", "0"],
    "dt nan": lambda d: ["simulate", "--speed", "300", "--dt", "nan"],
    "dt negative": lambda d: ["simulate", "--speed", "300", "--dt=-1e-5"],
    "speed zero": lambda d: ["simulate", "--speed", "0"],
    "speed nan": lambda d: ["simulate", "--speed", "nan"],
    "set force negative": lambda d: ["simulate", "--speed", "300", "--set-force", "-5"],
    "rate nan": lambda d: ["simulate", "--speed", "300", "--rate", "nan"],
    "no gpu": lambda d: ["simulate", "--speed", "300", "--device", "cuda:0"],
    "bad device": lambda d: ["simulate", "--speed", "300", "--device", "cuda:abc"],
    "simulate out unwritable": lambda d: ["simulate", "--speed", "300", "--out", str(d / "afile" / "run.npz")],
    "simulate out a folder": lambda d: ["simulate", "--speed", "300", "--out", str(d)],
    "simulate rerun unwritable": lambda d: ["simulate", "--speed", "300", "--rerun", str(d / "afile" / "r.rrd")],
    "two defects on one dropper": lambda d: ["simulate", "--speed", "300", "--defect", "5:4:-3", "--defect", "5:4:2"],
    "defect nan": lambda d: ["simulate", "--speed", "300", "--defect", "5:4:nan"],
    "shape out a folder": lambda d: ["shape", "--out", str(d)],
    "shape png unwritable": lambda d: ["shape", "--png", str(d / "afile" / "s.png")],
    "analyse missing": lambda d: ["analyse", str(d / "missing.npz")],
    "analyse empty": lambda d: ["analyse", str(d / "empty.npz")],
    "analyse truncated": lambda d: ["analyse", str(d / "trunc.npz")],
    "analyse not npz": lambda d: ["analyse", str(d / "text.txt")],
    "analyse nan t": lambda d: ["analyse", _trace(d / "nan_t.npz", t_s=np.full(400, np.nan))],
    "analyse text t": lambda d: ["analyse", _trace(d / "str_t.npz", t_s=np.array(["a"] * 400))],
    "analyse nan force": lambda d: ["analyse", _trace(d / "nan_f.npz", contact_force_N=np.r_[np.full(200, 150.0),
                                                                                          np.full(200, np.nan)])],
    "analyse nan force json": lambda d: ["analyse", "--json", _trace(d / "nan_fj.npz", contact_force_N=np.full(400, np.nan))],
    "analyse wrong shape": lambda d: ["analyse", _trace(d / "shape.npz", x_m=np.zeros((20, 20)))],
    "analyse png unwritable": lambda d: ["analyse", _trace(d / "ok.npz"), "--png", str(d / "afile" / "pics")],
    "analyse section outside": lambda d: ["analyse", _trace(d / "sec.npz", section_m=np.array([900.0, 1000.0]))],
    "report missing": lambda d: ["report", str(d / "missing.parquet")],
    "report empty": lambda d: ["report", str(d / "empty.parquet")],
    "report truncated": lambda d: ["report", str(d / "trunc.parquet")],
    "report foreign": lambda d: ["report", str(d / "foreign.parquet")],
    "mc dz reversed": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--dz-mm", "uniform:5:-10"],
    "mc dz negative std": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--dz-mm", "normal:0:-5"],
    "mc dz nan": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--dz-mm", "uniform:nan:5"],
    "mc grid short": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--grid", "5:1"],
    "mc grid letters": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--grid", "a:b:c"],
    "mc grid outside": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--grid", "99:1:-5"],
    "mc seed negative": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--seed", "-1"],
    "mc speed negative": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--speed", "-5"],
    "mc rerun sample outside": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--samples", "3",
                                          "--rerun-samples", "7"],
    "mc rerun dir unwritable": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--rerun-samples", "0",
                                          "--rerun-dir", str(d / "afile" / "rec")],
    "mc out unwritable": lambda d: ["montecarlo", "--out", str(d / "afile" / "mc.parquet")],
    "view text": lambda d: ["view", str(d / "text.txt")],
    "view npz without keys": lambda d: ["view", _trace(d / "nokeys.npz", t_s=np.zeros(3))],
    "model name not a string": lambda d: ["shape", "--model", str(d / "m42.toml")],
    "model field nan": lambda d: ["shape", "--model", str(d / "mnan.toml")],
    "model garbage": lambda d: ["shape", "--model", str(d / "garbage.toml")],
    "spans zero": lambda d: ["shape", "--spans", "0"],
    "mc ray address": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--ray", "nowhere"],
    "mc ray with recordings": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--ray", "--rerun-samples", "0"],
    "identify missing": lambda d: ["identify", str(d / "missing.npz")],
    "identify nan force": lambda d: ["identify", _trace(d / "inan.npz", contact_force_N=np.full(400, np.nan))],
    "identify short trace": lambda d: ["identify", _trace(d / "ishort.npz")],
    "identify speed negative": lambda d: ["identify", _trace(d / "ispeed.npz"), "--speed", "-5"],
    "identify section outside": lambda d: ["identify", _trace(d / "isec.npz"), "--section", "900", "1000"],
    "identify max defects": lambda d: ["identify", _trace(d / "imax.npz"), "--max-defects", "99"],
    "identify low rate": lambda d: ["identify", _trace(d / "irate.npz", t_s=np.arange(400) / 100.0)],
    "pantographs five": lambda d: ["simulate", "--speed", "300", "--pantographs", "5"],
    "spacing too small": lambda d: ["simulate", "--speed", "300", "--pantographs", "2", "--spacing", "1"],
    "train longer than the line": lambda d: ["simulate", "--speed", "300", "--pantographs", "2", "--spacing", "300"],
    "mc pantographs zero": lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--pantographs", "0"],
    "model train decreasing": lambda d: ["shape", "--model", str(d / "mtrain_bad.toml")],
    "identify on a train": lambda d: ["identify", _trace(d / "itrain.npz"), "--model", str(d / "mtrain.toml")],
    "identify png unwritable": lambda d: ["identify", _trace(d / "ipng.npz"), "--png", str(d / "afile" / "p")],
}


@pytest.fixture
def inputs(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    for p, data in _files(tmp_path).items():
        p.write_bytes(data)
    _trace(tmp_path / "full.npz")
    (tmp_path / "trunc.npz").write_bytes((tmp_path / "full.npz").read_bytes()[:300])
    pq.write_table(pa.table({"a": [1, 2, 3]}), tmp_path / "foreign.parquet")
    (tmp_path / "m42.toml").write_text('name = 42\n')
    (tmp_path / "mnan.toml").write_text('name = "x"\n[catenary]\nspans = 4\n[catenary.contact_wire]\ntension_N = nan\n')
    (tmp_path / "garbage.toml").write_bytes(b"\x00\xff[[[ ==")
    (tmp_path / "mtrain.toml").write_text('name = "train"\n[[trailing_pantographs]]\ndistance_m = 200.0\n')
    (tmp_path / "mtrain_bad.toml").write_text('name = "train"\n[[trailing_pantographs]]\ndistance_m = 200.0\n'
                                              '[[trailing_pantographs]]\ndistance_m = 100.0\n')
    return tmp_path


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line(case, inputs, capsys):
    argv = CASES[case](inputs)
    before = {p: p.stat().st_mtime_ns for p in inputs.rglob("*")}
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == 2, (case, rc, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("oclwarp: error: "), (case, err)
    assert out == "", (case, out)
    after = {p: p.stat().st_mtime_ns for p in inputs.rglob("*")}
    assert after == before, (case, set(after) ^ set(before))  # nothing written, nothing touched
