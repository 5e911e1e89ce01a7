"""Monte Carlo: a reproducible sampler, resume after interruption, failures recorded."""
import dataclasses

import numpy as np
import pyarrow.parquet as pq
import pytest

from oclwarp.analysis import Filtered
from oclwarp.mesh import build_mesh
from oclwarp.errors import StudyError
from oclwarp.model import load_model
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    m = load_model("en50318", 3)
    return m.with_element_length(1.0)


def test_sampler_is_deterministic(small):
    dz = DzDistribution.parse("normal:-5:2")
    a = sample_defects(small, 50, seed=7, dz=dz, defects_per_line=2)
    b = sample_defects(small, 50, seed=7, dz=dz, defects_per_line=2)
    c = sample_defects(small, 50, seed=8, dz=dz, defects_per_line=2)
    assert a == b and a != c
    assert all(len(s) == 2 and s[0] != s[1] for s in a)
    assert {d.span for s in a for d in s} <= {1, 2, 3}


def test_interrupted_study_resumes_to_the_same_table(small, tmp_path):
    dz = DzDistribution.parse("choice:-3,-4,-30")  # -30 mm is infeasible at every dropper
    sets = sample_defects(small, 6, seed=3, dz=dz)
    full = tmp_path / "full.parquet"
    recorded, runs = {}, {}

    def on_record(res, q, i):
        recorded[i] = res.positions[q].shape
        runs[i] = (res.runs[q], res.rate_hz)

    run_study(small, sets, full, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False,
                                               workers=1, record_samples=(0, 3)), on_record=on_record)
    assert sorted(recorded) == [0, 3] and all(s[1:] == (build_mesh(small.catenary).n_nodes, 3) for s in recorded.values())
    # a run carries its leading trace's filtering (the study reads it instead of filtering again): the trace's own
    assert runs and all(run.stats is not None for run, _ in runs.values())
    for run, rate in runs.values():
        alone = Filtered.of(run.t_s, run.x_m, run.contact_force_N, rate)
        assert np.array_equal(run.filtered.force_N, alone.force_N) and np.array_equal(run.filtered.x_m, alone.x_m)
    cut = tmp_path / "cut.parquet"
    s1 = run_study(small, sets, cut, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False,
                   workers=1, stop_after_batches=1))
    assert not s1["complete"] and not cut.exists()
    # the rest through the worker pool that runs the host preparation ahead of the engine
    s2 = run_study(small, sets, cut, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False,
                                                   workers=2))
    assert s2["complete"] and s2["batches_run_now"] == 2 and s2["host_processes"] == 2
    # where the wall went: the main thread's parts, each timed apart, add up to no more than it,
    # the engine's time within the simulate calls; the rows and their writing, in a thread beside
    # the engine, within it too; no reference run on the resume (the first study wrote it)
    main = ("start_s", "reference_s", "gpu_wait_for_host_s", "simulate_calls_s")
    assert all(s2[k] >= 0 for k in main) and s2["analysis_s"] > 0 and s2["writing_s"] > 0
    assert sum(s2[k] for k in main) <= s2["wall_s"] and 0 < s2["engine_s"] <= s2["simulate_calls_s"]
    assert s2["analysis_s"] + s2["writing_s"] <= s2["wall_s"]
    assert s2["reference_s"] == 0 and s1["reference_s"] > 0
    a, b = pq.read_table(full).to_pydict(), pq.read_table(cut).to_pydict()
    assert a == b and a["sample"] == list(range(6))
    status = a["status"]
    assert any(s == "ok" for s in status) and any(s != "ok" for s in status)
    for s, drops, dzs in zip(status, a["defect_dropper"], a["defect_dz_mm"]):
        if s != "ok":
            assert "infeasible" in s and dzs[0] == pytest.approx(-30.0)
    ok = [i for i, s in enumerate(status) if s == "ok"]
    assert all(np.isfinite(a["local_peak_N"][i]) for i in ok)
    pytest.importorskip("matplotlib", reason="the report's pictures need matplotlib")
    from oclwarp.viz.montecarlo import report_pngs

    pics = report_pngs(full, tmp_path / "png")
    assert all(p.stat().st_size > 5000 for p in pics)
    with pytest.raises(StudyError, match="a finished study with other inputs.*speed_m_s: 80.0 there, 70.0 now"):
        run_study(small, sets, full, StudySettings(speed_m_s=70.0, batch=2, device="cpu", progress=False, workers=1))


def test_a_resume_with_an_edited_model_is_refused_and_names_it(tmp_path):
    m = load_model("en50318", 4)
    sets = sample_defects(m, 4, seed=1, dz=DzDistribution.parse("choice:-3"))
    out = tmp_path / "s.parquet"
    run_study(m, sets, out, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False, workers=1,
              stop_after_batches=0))
    edited = dataclasses.replace(m, catenary=dataclasses.replace(
        m.catenary, contact_wire=dataclasses.replace(m.catenary.contact_wire, tension_N=15000.0)))
    with pytest.raises(StudyError, match="an unfinished study with other inputs.*model_sha256"):
        run_study(edited, sets, out, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False,
                                                   workers=1))
    renamed = dataclasses.replace(m, name="another name")  # the content decides, not the name
    s = run_study(renamed, sets, out, StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64,
                                                    progress=False, workers=1, stop_after_batches=1))
    assert s["batches_run_now"] == 1


def test_one_process_per_study_and_the_lock_dies_with_its_holder(tmp_path):
    """A second process is told who holds the study; a holder killed by SIGKILL frees it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from oclwarp.study import StudyLock

    out = tmp_path / "s.parquet"
    code = ("import sys, time; from pathlib import Path; from oclwarp.study import StudyLock\n"
            "with StudyLock(Path(sys.argv[1])):\n    print('held', flush=True); time.sleep(60)\n")
    holder = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(StudyError, match=f"process {holder.pid} on .* is running this study"):
        with StudyLock(out):
            pass
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    time.sleep(0.1)
    with StudyLock(out):  # the OS released the dead holder's lock
        pass


def test_a_damaged_study_heals_when_it_resumes(small, tmp_path):
    """A truncated part, a part holding other samples and a corrupt healthy reference are found
    when the study opens, set aside as *.bad (never deleted) and run again: the table equals an
    undamaged study's."""
    import shutil

    sets = sample_defects(small, 6, seed=3, dz=DzDistribution.parse("choice:-3,-4"))
    settings = StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False, workers=1)
    full = tmp_path / "full.parquet"
    run_study(small, sets, full, settings)
    out = tmp_path / "cut.parquet"
    run_study(small, sets, out, dataclasses.replace(settings, stop_after_batches=2))
    parts = out.with_name(out.name + ".parts")
    p0, p1 = parts / "batch_00000.parquet", parts / "batch_00001.parquet"
    p0.write_bytes(p0.read_bytes()[:60])  # cut off mid-write by something other than the study
    shutil.copy(full.with_name(full.name + ".parts") / "batch_00002.parquet", p1)  # another batch's rows
    (parts / "reference.npz").write_bytes(b"PK\x03\x04 not a zip")
    s = run_study(small, sets, out, settings)
    assert s["complete"] and s["batches_run_now"] == 3
    assert sorted(p.name for p in parts.glob("*.bad")) == ["batch_00000.parquet.bad", "batch_00001.parquet.bad",
                                                            "reference.npz.bad"]
    assert pq.read_table(out).to_pydict() == pq.read_table(full).to_pydict()


def test_parts_without_a_manifest_are_refused_before_anything_is_written(small, tmp_path):
    sets = sample_defects(small, 2, seed=3, dz=DzDistribution.parse("choice:-3"))
    out = tmp_path / "s.parquet"
    parts = out.with_name(out.name + ".parts")
    parts.mkdir()
    (parts / "batch_00000.parquet").write_bytes(b"rows of some study")
    with pytest.raises(StudyError, match="holds parts but no manifest"):
        run_study(small, sets, out, StudySettings(speed_m_s=80.0, batch=2, device="cpu", progress=False, workers=1))
    # the study's lock file (an OS lock, kept beside --out) aside, nothing new
    assert sorted(p.name for p in tmp_path.rglob("*") if p.suffix != ".lock") == ["batch_00000.parquet",
                                                                                 "s.parquet.parts"]


@pytest.mark.parametrize("where,error", [("fsync", "ENOSPC"), ("replace", "EACCES")])
def test_a_full_disk_or_no_permission_names_the_file_and_leaves_nothing_half_written(tmp_path, capsys, monkeypatch,
                                                                                   where, error):
    """The write of --out fails as on a full disk (its data) or without permission (its rename
    into place): exit 2, one line naming --out's file and the fault, no temporary file beside it."""
    import errno
    import os

    import oclwarp.io
    from oclwarp.cli import main

    code = getattr(errno, error)

    def fail(*a):
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(oclwarp.io.os, where, fail)
    out = tmp_path / "shape.npz"
    assert main(["shape", "--spans", "2", "--out", str(out)]) == 2
    assert f"oclwarp: error: {out}: {os.strerror(code)}" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_study_says_how_to_resume_and_resumes(tmp_path):
    """Ctrl-C (SIGINT) in the middle of a study: exit 2 with one line that says the study can be
    resumed and how; the finished batches stay, and the same command finishes the study."""
    import os
    import signal
    import subprocess
    import sys
    import time

    SAMPLES = 12
    (tmp_path / "m.toml").write_text('[catenary]\nspans = 3\nmax_element_length_m = 1.0\n')
    out = tmp_path / "s.parquet"
    cmd = [sys.executable, "-m", "oclwarp", "montecarlo", "--model", str(tmp_path / "m.toml"), "--samples", str(SAMPLES),
           "--batch", "1", "--speed", "288", "--device", "cpu", "--precision", "64", "--workers", "1",
           "--dz-mm", "choice:-3", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    # SIGINT as a terminal gives it, whatever the suite's own: a shell's background job starts
    # with SIGINT ignored, and Python then keeps it ignored
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    parts = out.with_name(out.name + ".parts")
    t0 = time.time()
    while not list(parts.glob("batch_*.parquet")) and time.time() - t0 < 120:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    lines = [ln for ln in err.splitlines() if ln.startswith("oclwarp: error: ")]
    assert proc.returncode == 2 and lines, err
    assert "interrupted; the study keeps the batches it finished: run the same command again to resume" in lines[-1]
    kept = len(list(parts.glob("batch_*.parquet")))
    assert 1 <= kept < SAMPLES and not out.exists()
    r = subprocess.run(cmd + ["--json"], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import json

    s = json.loads(r.stdout)
    assert s["complete"] and s["batches_run_now"] == SAMPLES - kept


def test_report_reads_as_text():
    from oclwarp.cli.report import report_text

    text = report_text({"ok": 5, "failed": 2, "failures": {"infeasible design": 2}, "detector_hit_rate": 0.6,
                        "local_peak_N_range": [180.04, 240.5]})
    assert text.splitlines() == ["7 samples: 5 ok, 2 failed (2 infeasible design)",
                                 "detector hit rate: 60.0 % of the samples ok",
                                 "local peak at the defects: 180.0 .. 240.5 N"]
    assert "{" not in text and "[" not in text
