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
    "identify irregularity prior": lambda d: ["identify", _trace(d / "iirr.npz"), "--irregularity-mm", "-1"],
    "identify whole run and a section": lambda d: ["identify", _trace(d / "iwr.npz"), "--whole-run", "--section", "0", "55"],
    "identify csv of one section": lambda d: ["identify", _trace(d / "icsv.npz"), "--csv", str(d / "s.csv")],
    "identify whole run on a short trace": lambda d: ["identify", _trace(d / "iwshort.npz"), "--whole-run"],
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


# inputs that are each valid but do not fit together, and inputs that reached an internal
# error: exit 2 and one line that says what disagrees (the needle)
MISFITS = {
    "shape of another line": (lambda d: ["simulate", "--speed", "250", "--model", str(d / "t27.toml"), "--shape",
                                         str(d / "s22.npz")],
                              "was solved for another line (catenary.contact_wire.tension_N 22000.0 there, 27000.0 now)"),
    "reference of another line": (lambda d: ["analyse", _trace(d / "a.npz"), "--reference",
                                             _trace(d / "b.npz", span_length_m=np.array(60.0))],
                                  "reference: its line's span length is 60 m, the trace's 55 m"),
    "reference of another section": (lambda d: ["analyse", _trace(d / "a.npz", section_m=np.array([12.0, 30.0])),
                                                "--reference", _trace(d / "b.npz", section_m=np.array([14.0, 30.0]))],
                                     "reference: its section is 14 .. 30 m, the trace's 12 .. 30 m"),
    "speed against x over t": (lambda d: ["analyse", _trace(d / "v.npz", speed_kmh=np.array(100.0))],
                               "the stored speed 100 km/h and the trace's own x over t (288 km/h) disagree"),
    "time in integer seconds": (lambda d: ["analyse", _trace(d / "ts.npz", t_s=np.arange(400),
                                                             x_m=10.0 + 80.0 * np.arange(400), speed_kmh=np.array(288.0))],
                                "t_s is sampled at 1 Hz; allowed >= 100 Hz (is t_s in seconds?)"),
    "time in ms": (lambda d: ["analyse", _trace(d / "tms.npz", t_s=np.arange(400) * 1.0,
                                                speed_kmh=np.array(0.288))],
                   "t_s is sampled at 1 Hz; allowed >= 100 Hz (is t_s in seconds?)"),
    "time at two rates": (lambda d: ["analyse", _trace(d / "tj.npz", t_s=np.r_[np.arange(200) / 1000.0,
                                                                            0.2 + np.arange(200) / 500.0])],
                          "t_s is not sampled at one rate"),
    "negative force": (lambda d: ["analyse", _trace(d / "fneg.npz", contact_force_N=np.full(400, -60.0))],
                       "contact_force_N reaches -60.0 N: a contact force only presses"),
    "constant x": (lambda d: ["analyse", _trace(d / "x0.npz", x_m=np.full(400, 50.0), speed_kmh=np.array(0.0))],
                   "x_m must increase from sample to sample (the pantograph moving along the line)"),
    "x going back": (lambda d: ["analyse", _trace(d / "xb.npz", x_m=10.0 + 80.0 * np.abs(np.arange(400) / 1000.0 - 0.1))],
                     "x_m must increase from sample to sample"),
    "npy named npz": (lambda d: ["analyse", str(d / "array.npz")], "a single array (.npy), not an .npz"),
    "identify a trace of another line": (lambda d: ["identify", _trace(d / "i60.npz", span_length_m=np.array(60.0))],
                                         "the trace's line has spans of 60 m and droppers 5 m apart, the model's 55 m"),
    "identify a trace longer than the line": (lambda d: ["identify", _trace(d / "ilong.npz", x_m=600.0 + 80.0 * np.arange(400) / 1000.0)],
                                              "off the model's line (0 .. 550 m, 10 spans)"),
    "identify a speed far from the trace's": (lambda d: ["identify", _trace(d / "iv.npz", dropper_interval_m=np.array(5.75)),
                                                         "--speed", "200"],
                                              "--speed 200 km/h is far from the trace's own x over t (288 km/h)"),
    "section narrower than a sample": (lambda d: ["simulate", "--speed", "300", "--spans", "3", "--section", "60", "60.1"],
                                       "--section 60 .. 60.1 m holds 1 samples at 300 km/h and 1000 Hz"),
    "set force zero": (lambda d: ["simulate", "--speed", "300", "--spans", "3", "--set-force", "0"],
                       "--set-force 0 N is out of range: allowed 0 < F <= 1000 N"),
    "too many steps": (lambda d: ["simulate", "--speed", "300", "--spans", "3", "--dt", "1e-9"],
                       "--dt 1e-09 s: the run would take"),
    "a subnormal step": (lambda d: ["simulate", "--speed", "300", "--spans", "3", "--dt", "5e-324"],
                         "--dt 4.94e-324 s: one sample alone would take inf steps; allowed up to 1e+08"),
    "a sample past the bound": (lambda d: ["simulate", "--speed", "300", "--spans", "3", "--dt", "1e-310"],
                                "--dt 1e-310 s: one sample alone would take 1e+307 steps; allowed up to 1e+08"),
    "speed too slow": (lambda d: ["simulate", "--speed", "0.5", "--spans", "3"],
                       "--speed 0.5 km/h is too slow for this run"),
    "empty model file": (lambda d: ["shape", "--model", str(d / "empty.toml")], "the file describes nothing"),
    # a steady arm is a cable: with no zigzag to pull it across the track it stands vertical and TCUD fails
    "a line without stagger": (lambda d: ["shape", "--model", str(d / "no_stagger.toml")],
                               "the steady arm at support 1 is pulled across the track by under 1 N against its "
                               "vertical load of 100.9 N (the contact wire's stagger there +0 mm): a steady arm is a "
                               "cable element here, held in tension by the wire's zigzag alone, so give a larger "
                               "stagger_m"),
    "model name with a bell": (lambda d: ["shape", "--model", str(d / "bell.toml")], "printable characters"),
    "grid entry twice": (lambda d: ["montecarlo", "--out", str(d / "mc.parquet"), "--grid", "5:1,1:-5"],
                         "dropper 1 given twice"),
    "study out not parquet": (lambda d: ["montecarlo", "--out", str(d / "mc.csv")], "give a name ending in .parquet"),
    "abbreviated option": (lambda d: ["simulate", "--spe", "300"], "the following arguments are required: --speed"),
}


@pytest.fixture
def misfit_inputs(inputs):
    main(["shape", "--spans", "3", "--out", str(inputs / "s22.npz")])
    (inputs / "t27.toml").write_text('[catenary]\nspans = 3\n[catenary.contact_wire]\ntension_N = 27000.0\n')
    (inputs / "empty.toml").write_text("# nothing but a comment\n")
    (inputs / "no_stagger.toml").write_text("[catenary]\nspans = 3\nstagger_m = 0.0\nmessenger_stagger_m = 0.0\n")
    (inputs / "bell.toml").write_text('name = "a\\u0007b"\n')
    with open(inputs / "array.npz", "wb") as fh:
        np.save(fh, np.arange(10.0))
    return inputs


@pytest.mark.parametrize("case", sorted(MISFITS))
def test_inputs_that_do_not_fit_together_say_what_disagrees(case, misfit_inputs, capsys):
    argv, needle = MISFITS[case]
    capsys.readouterr()
    before = {p: p.stat().st_mtime_ns for p in misfit_inputs.rglob("*")}
    rc = main(argv(misfit_inputs))
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("oclwarp: error: "), (case, err)
    assert needle in lines[0], (case, lines[0])
    assert out == ""
    after = {p: p.stat().st_mtime_ns for p in misfit_inputs.rglob("*") if p.name not in ("a.npz", "b.npz")}
    assert all(after[p] == before.get(p) for p in after if p in before)


class Accepted(BaseException):
    """Raised in place of the engine's time stepping: the input passed every check."""


@pytest.mark.parametrize("argv,warning", [
    (["simulate", "--speed", "300", "--spans", "3", "--spacing", "100"], "--spacing is not used without --pantographs"),
    (["simulate", "--speed", "300", "--spans", "3", "--seed", "4"], "--seed is not used without a random --irregularity"),
    (["simulate", "--speed", "300", "--spans", "3", "--defect", "2:4:0"], "--defect 2:4:0 is no defect (dz 0 mm)"),
])
def test_harmless_misfits_warn_and_run(argv, warning, capsys, monkeypatch):
    import oclwarp.simulate as sim

    def stop(*a, **k):
        raise Accepted

    monkeypatch.setattr(sim, "run_batch", stop)
    with pytest.raises(Accepted):
        main(argv + ["--device", "cpu"])
    assert f"oclwarp: warning: {warning}" in capsys.readouterr().err


def test_odd_but_valid_model_files_run(tmp_path, capsys):
    """An integral float for an integer field and a byte-order mark are the same description."""
    import json

    (tmp_path / "f.toml").write_text('[catenary]\nspans = 4.0\n')
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf[catenary]\nspans = 4\n")
    for name in ("f.toml", "bom.toml"):
        assert main(["shape", "--model", str(tmp_path / name), "--json"]) == 0
        assert len(json.loads(capsys.readouterr().out)["supports"]) == 5


def test_the_command_line_says_its_version_and_a_closed_pipe_is_no_error():
    import subprocess
    import sys

    from oclwarp import __version__

    r = subprocess.run([sys.executable, "-m", "oclwarp", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == f"oclwarp {__version__}"
    r = subprocess.run(f"{sys.executable} -m oclwarp shape --spans 3 | head -1", shell=True, capture_output=True,
                       text=True)
    assert r.returncode == 0 and r.stdout.startswith("TCUD") and "Error" not in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(["bash", "-c", f"set -o pipefail; {sys.executable} -m oclwarp shape --spans 3 | head -1"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_help_says_each_default_once():
    from oclwarp.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices
    for name, parser in sub.items():
        text = parser.format_help()
        assert "(default: None)" not in text, name
        for block in text.split("\n  -"):
            assert block.count("default") <= 1, (name, block)


def test_analyse_says_when_its_model_is_not_used(tmp_path, capsys):
    assert main(["analyse", _trace(tmp_path / "run.npz"), "--model", "en50318", "--json"]) == 0
    err = capsys.readouterr().err
    assert "oclwarp: warning: --model en50318 is not used: " in err and "carries its line's span" in err
    assert main(["analyse", _trace(tmp_path / "run.npz"), "--json"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_a_speed_near_zero_is_too_slow_without_an_overflow_warning():
    """A positive speed so small that the run's time overflows (a float64 subnormal, as a fuzzer
    draws) gets the too-slow error and its allowed range, with no RuntimeWarning on the way."""
    import warnings

    from oclwarp.errors import OptionError
    from oclwarp.model import load_model
    from oclwarp.results import run_plan

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(OptionError, match="is too slow for this run.*a speed of at least"):
            run_plan(load_model("en50318").catenary, np.float64(1e-310))
