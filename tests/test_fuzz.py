"""Property-based fuzzing of the command line (hypothesis): model files with mutated, wrongly
typed or missing fields and garbage bytes; option values; input traces that are truncated,
non-finite or misshapen. The property: exit 0, or exit 2 with one deliberate error line (never
the catch-all that stands in for a traceback), and no partial file left behind."""
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from oclwarp.cli import main  # noqa: E402
from oclwarp.model import load_model, model_to_toml  # noqa: E402

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
CATCH_ALL = "(run with -v for the traceback)"


class Accepted(BaseException):
    """Raised in place of the engine's time stepping: the input passed every check."""


@pytest.fixture
def no_time_stepping(monkeypatch):
    import oclwarp.study.run as study_run
    import oclwarp.simulate as sim

    def stop(*a, **k):
        raise Accepted

    monkeypatch.setattr(sim, "run_batch", stop)
    monkeypatch.setattr(study_run, "_run", stop)


def _check(argv, capsys, folder: Path):
    before = set(folder.rglob("*"))
    try:
        rc = main(argv)
    except Accepted:
        rc = 0
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("Warp")]
    assert rc in (0, 2), (argv, rc)
    if rc == 2:
        assert lines and lines[-1].startswith("oclwarp: error: ") and CATCH_ALL not in lines[-1], (argv, err)
        assert out == "", (argv, out)
    left = {p for p in set(folder.rglob("*")) - before if p.suffix in (".tmp", ".part") or p.name.startswith(".")}
    assert not left, (argv, left)


BASE = tomllib.loads(model_to_toml(load_model("en50318")))
FIELDS = [(sec, key) for sec, table in BASE.items() if isinstance(table, dict) for key in table
          if not isinstance(table[key], dict)]
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**9, 10**9),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                   st.lists(st.floats(-1e3, 1e3), max_size=12))


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v)))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode().replace('"', '\\"') + '"'
    return "[" + ", ".join(_toml(x) for x in v) + "]"


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(FIELDS), VALUES), min_size=1, max_size=3),
       drop=st.sampled_from([None] + sorted(k for k, v in BASE.items() if isinstance(v, dict))),
       garbage=st.one_of(st.none(), st.binary(max_size=64)))
def test_mutated_model_files(tmp_path, capsys, edits, drop, garbage):
    text = model_to_toml(load_model("en50318"))
    lines = text.splitlines()
    for (sec, key), value in edits:
        if value is None:
            continue
        section = None
        for i, ln in enumerate(lines):
            if ln.startswith("["):
                section = ln.strip("[]").split(".")[-1] if ln.count(".") else ln.strip("[]")
            if section == sec and ln.split(" = ")[0] == key:
                lines[i] = f"{key} = {_toml(value)}"
    if drop:
        lines = [ln for ln in lines if ln.strip() != f"[{drop}]"]
    path = tmp_path / "m.toml"
    path.write_bytes(("\n".join(lines) + "\n").encode() + (garbage or b""))
    _check(["shape", "--model", str(path), "--spans", "2", "--json", "--out", str(tmp_path / "s.npz")], capsys,
           tmp_path)


@FUZZ
@given(speed=st.one_of(st.floats(allow_nan=True), st.sampled_from(["", "abc", "1e400"])),
       dt=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
       rate=st.one_of(st.none(), st.floats(-10, 1e5)),
       defect=st.one_of(st.none(), st.text(max_size=12), st.sampled_from(["2:5:-3", "1:1:4", "2:5:-3:1"])),
       section=st.one_of(st.none(), st.tuples(st.floats(-50, 200), st.floats(-50, 200))),
       device=st.sampled_from(["cpu", "cuda", "cuda:7", "gpu", "cuda:-1"]))
def test_simulate_options(tmp_path, capsys, no_time_stepping, speed, dt, rate, defect, section, device):
    argv = ["simulate", "--spans", "2", f"--speed={speed}", f"--device={device}", "--json"]
    argv += [] if dt is None else [f"--dt={dt}"]
    argv += [] if rate is None else [f"--rate={rate}"]
    argv += [] if defect is None else [f"--defect={defect}"]
    argv += [] if section is None else ["--section", f"{section[0]}", f"{section[1]}"]
    _check(argv, capsys, tmp_path)


@FUZZ
@given(dz=st.text(max_size=16) | st.sampled_from(["uniform:-10:5", "normal:0:2", "choice:-3,-4", "uniform:5:-1"]),
       grid=st.one_of(st.none(), st.text(max_size=12), st.sampled_from(["2:1,2:-3", "9:1:-3", "2:10:-3"])),
       seed=st.integers(-5, 2**64), samples=st.integers(-3, 20), batch=st.integers(-3, 100000))
def test_montecarlo_options(tmp_path, capsys, no_time_stepping, dz, grid, seed, samples, batch):
    argv = ["montecarlo", "--spans", "4", f"--dz-mm={dz}", f"--seed={seed}", f"--samples={samples}",
            f"--batch={batch}", "--device", "cpu", "--json", "--out", str(tmp_path / "mc.parquet")]
    argv += [] if grid is None else [f"--grid={grid}"]
    _check(argv, capsys, tmp_path)
    assert not (tmp_path / "mc.parquet").exists()


ARRAY = st.one_of(
    st.integers(0, 300).map(lambda n: np.linspace(0, 1, n)),
    st.integers(50, 300).map(lambda n: np.full(n, np.nan)),
    st.just(np.array(["x"] * 60)),
    st.just(np.zeros((10, 10))),
    st.just(np.array(3.0)),
    st.integers(50, 300).map(np.arange),  # integer seconds (or samples)
    st.integers(50, 300).map(lambda n: np.arange(n) * 1.0),  # milliseconds taken for seconds
    st.integers(50, 300).map(lambda n: np.sort(np.random.default_rng(n).uniform(0, 1, n))),  # no one rate
    st.integers(50, 300).map(lambda n: np.linspace(1, 0, n)),  # backwards
    st.integers(50, 300).map(lambda n: -np.linspace(0, 10, n)),  # pushing forces once scaled
)


@FUZZ
@given(t=ARRAY, x=ARRAY, f=ARRAY, cut=st.one_of(st.none(), st.integers(0, 400)),
       extra=st.dictionaries(st.sampled_from(["speed_kmh", "section_m", "span_length_m", "dropper_interval_m"]),
                             st.one_of(st.floats(allow_nan=True), st.lists(st.floats(-100, 1000), max_size=3)),
                             max_size=3),
       as_npy=st.booleans())
def test_analyse_traces(tmp_path, capsys, t, x, f, cut, extra, as_npy):
    path = tmp_path / "trace.npz"
    def scaled(a, k, c):  # numbers into the range of a real trace; other dtypes as they are
        return a * k + c if np.issubdtype(a.dtype, np.number) else a

    arrays = {"t_s": t, "x_m": scaled(x, 80, 5), "contact_force_N": scaled(f, 30, 150)}
    arrays.update({k: np.asarray(v, dtype=float) for k, v in extra.items()})
    if as_npy:  # one array saved as .npy under an .npz name
        with open(path, "wb") as fh:
            np.save(fh, arrays["contact_force_N"])
    else:
        np.savez(path, **arrays)
    if cut is not None:
        path.write_bytes(path.read_bytes()[:cut])
    _check(["analyse", str(path), "--json"], capsys, tmp_path)


@FUZZ
@given(head=st.sampled_from([b"", b"\xef\xbb\xbf", b"# a comment\n", b"\n\n"]),
       spans=st.one_of(st.none(), st.sampled_from(["4.0", "4.5", "4", "-4.0", "1e3", "inf", '"4"'])),
       name=st.one_of(st.none(), st.text(max_size=6)))
def test_model_file_framing(tmp_path, capsys, head, spans, name):
    body = (b"" if name is None else f"name = {_toml(name)}\n".encode()) + \
        (b"" if spans is None else f"[catenary]\nspans = {spans}\n".encode())
    path = tmp_path / "m.toml"
    path.write_bytes(head + body)
    _check(["shape", "--model", str(path), "--json"], capsys, tmp_path)


@pytest.fixture
def no_lines(monkeypatch):
    import oclwarp.identify as ident

    class Lines:  # each trace's target built from the trace, stopped where its first lines would be simulated
        def __init__(self, *a, **k):
            pass

        def simulate(self, keys):
            raise Accepted

        def close(self):
            pass

    monkeypatch.setattr(ident, "_Lines", Lines)


def _line_trace(path: Path, shift_m: float, rate_hz: float, stretch: float, span_m: float | None) -> None:
    """A trace of the whole `en50318` line at 320 km/h, as `simulate --out` would give it, its x
    shifted, its sample rate, its time stretched (the stored speed then wrong) and its stored
    span length as given (the force a smooth stand-in: only the checks before any line is built
    read it)."""
    c = load_model("en50318").catenary
    t = np.arange(0.0, c.length_m / (320 / 3.6), 1.0 / rate_hz)
    x = t * 320 / 3.6
    np.savez(path, t_s=t * stretch, x_m=x + shift_m, contact_force_N=170 + 30 * np.sin(2 * np.pi * x / c.dropper_interval_m),
             speed_kmh=np.array([320.0]), span_length_m=np.array([span_m or c.typical_span_m]),
             dropper_interval_m=np.array([c.dropper_interval_m]))


@FUZZ
@given(speed=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(["", "abc", "1e400"])),
       section=st.one_of(st.none(), st.tuples(st.floats(-100, 700) | st.just(math.nan), st.floats(-100, 700))),
       max_defects=st.one_of(st.none(), st.integers(-3, 30)),
       irregularity=st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
       spans=st.one_of(st.none(), st.integers(-2, 40)),
       whole_run=st.booleans(), csv=st.booleans(),
       png=st.sampled_from([None, "here", "missing/folder"]),
       precision=st.sampled_from([None, "32", "64", "16"]),
       device=st.sampled_from(["cpu", "cuda:7", "gpu"]),
       shift=st.sampled_from([0.0, 0.0, 0.0, -30.0, 200.0, -700.0]), rate=st.sampled_from([1000.0, 1000.0, 60.0, 20.0]),
       stretch=st.sampled_from([1.0, 1.0, 1.0, 1.03, 1.2, -1.0]), span=st.sampled_from([None, None, 50.0]))
def test_identify_options(tmp_path, capsys, no_lines, speed, section, max_defects, irregularity, spans, whole_run,
                          csv, png, precision, device, shift, rate, stretch, span):
    trace = tmp_path / "trace.npz"
    _line_trace(trace, shift, rate, stretch, span)
    argv = ["identify", str(trace), "--model", "en50318", f"--device={device}", "--json"]
    argv += [] if speed is None else [f"--speed={speed}"]
    argv += [] if section is None else ["--section", f"{section[0]}", f"{section[1]}"]
    argv += [] if max_defects is None else [f"--max-defects={max_defects}"]
    argv += [] if irregularity is None else [f"--irregularity-mm={irregularity}"]
    argv += [] if spans is None else [f"--spans={spans}"]
    argv += ["--whole-run"] * whole_run + ["--csv", str(tmp_path / "suspects.csv")] * csv
    argv += [] if png is None else ["--png", str(tmp_path / png)]
    argv += [] if precision is None else ["--precision", precision]
    _check(argv, capsys, tmp_path)
    assert not (tmp_path / "suspects.csv").exists() and not list(tmp_path.rglob("*.png"))
