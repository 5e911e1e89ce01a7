"""Monte Carlo on Ray (a local cluster of two CPU workers): the same table as one process, and
a worker killed mid-study survived with the same table."""
import glob
import os
import signal
import subprocess
import sys
import threading
import time

import pyarrow.parquet as pq
import pytest

from oclwarp.errors import ClusterError, OptionError
from oclwarp.model import load_model
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance of two CPU slots, with the dashboard its state API needs."""
    ray.init(num_cpus=2, include_dashboard=True, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def small():
    m = load_model("en50318", 3)
    return m.with_element_length(1.0)


def study(small, sets, out, **kw):
    hook = kw.pop("on_record", None)
    kw.setdefault("speed_m_s", 80.0)
    return run_study(small, sets, out, StudySettings(batch=2, device="cpu", precision=64, progress=False, **kw),
                     on_record=hook)


def test_ray_study_writes_the_in_process_table(small, tmp_path, cluster, capfd):
    """Same seed, same samples: the rows equal exactly (float64 on the CPU), failed samples
    included; the study ran on two engines and Ray logged no error line (its core's
    `[... E pid pid] file.cc:line:` lines); a resume on Ray after an interruption completes it
    with no row lost or doubled."""
    import re

    sets = sample_defects(small, 8, seed=3, dz=DzDistribution.parse("choice:-3,-4,-30"))
    study(small, sets, tmp_path / "one.parquet", workers=1)
    capfd.readouterr()
    s = study(small, sets, tmp_path / "ray.parquet", workers=2, ray_address="local")
    assert not re.search(r" E \d+ \d+\] \S+\.cc:\d+", capfd.readouterr().err)
    assert s["complete"] and s["ray_engines"] == 2 and s["ray_engine_kind"] == "CPU"
    # where the time went: the engines' time in the batches is within two engines' span of them
    assert 0 < s["ray_in_engines_s"] <= 2 * s["ray_batches_s"] and s["ray_reference_s"] > 0
    one, on_ray = pq.read_table(tmp_path / "one.parquet").to_pydict(), pq.read_table(tmp_path / "ray.parquet").to_pydict()
    assert one == on_ray and on_ray["sample"] == list(range(8)) and "ok" in on_ray["status"]
    assert any(st != "ok" for st in on_ray["status"])
    cut = tmp_path / "cut.parquet"
    assert not study(small, sets, cut, workers=2, ray_address="local", stop_after_batches=2)["complete"]
    # the next study finds this driver's engines kept, with their processes (and their last
    # study's context, which a study of another spec replaces): the same rows
    pids = _kept_engine_pids()
    s = study(small, sets, cut, workers=2, ray_address="local")
    assert s["complete"] and s["batches_run_now"] == 2 and s["ray_actors_kept"]
    assert pq.read_table(cut).to_pydict() == one and _kept_engine_pids() == pids
    other = study(small, sets[:4], tmp_path / "faster.parquet", workers=2, ray_address="local", speed_m_s=85.0)
    assert other["ray_actors_kept"] and _kept_engine_pids() == pids
    assert pq.read_table(tmp_path / "faster.parquet").to_pydict()["local_peak_N"] != one["local_peak_N"][:4]
    # another shape of engines (one, not two) ends the kept ones and makes its own
    s = study(small, sets[:2], tmp_path / "one_engine.parquet", workers=1, ray_address="local")
    assert not s["ray_actors_kept"] and s["ray_engines"] == 1 and not set(_kept_engine_pids()) & set(pids)


def _kept_engine_pids():
    from oclwarp.study.cluster import _KEPT

    (engines, _), = _KEPT.values()
    return sorted(ray.get([e.pid.remote() for e in engines]))


def test_a_killed_worker_is_survived_with_the_same_table(small, tmp_path, cluster):
    """An engine's process, found through Ray's state API once the first batch is written, gets
    SIGKILL: Ray restarts it and retries its batch; every sample is there once, as in one process."""
    from ray.util.state import list_actors

    sets = sample_defects(small, 24, seed=5, dz=DzDistribution.parse("uniform:-6:4"))
    study(small, sets, tmp_path / "one.parquet", workers=1)
    out = tmp_path / "ray.parquet"
    killed = []

    def kill_an_engine():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 300 and not out.exists():
            if glob.glob(str(out) + ".parts/batch_*.parquet"):  # the engines are at work
                alive = list_actors(filters=[("class_name", "=", "Engine"), ("state", "=", "ALIVE")])
                if alive:
                    os.kill(alive[0].pid, signal.SIGKILL)
                    killed.append(len(glob.glob(str(out) + ".parts/batch_*.parquet")))
                    return
            time.sleep(0.05)

    th = threading.Thread(target=kill_an_engine)
    th.start()
    s = study(small, sets, out, workers=2, ray_address="local")
    th.join()
    assert killed and killed[0] < 12, killed  # killed with batches still to run
    assert s["complete"] and s["batches_run_now"] == 12
    table = pq.read_table(out).to_pydict()
    assert table == pq.read_table(tmp_path / "one.parquet").to_pydict() and table["sample"] == list(range(24))


def test_bad_addresses_and_missing_ray_are_clear_errors(small, tmp_path):
    sets = sample_defects(small, 2, seed=1, dz=DzDistribution.parse("choice:-3"))
    with pytest.raises(ClusterError, match="ray_address 'nowhere' is out of range"):
        study(small, sets, tmp_path / "x.parquet", ray_address="nowhere")
    with pytest.raises(OptionError, match="record_samples with ray_address"):
        study(small, sets, tmp_path / "x.parquet", ray_address="local", record_samples=(0,))
    assert not any(tmp_path.iterdir())
    # the engine and the plain command line import and run where Ray is missing
    code = ("import sys; sys.modules['ray'] = None\n"
            "from oclwarp import simulate, study, identify\n"
            "from oclwarp.cli import main\n"
            "assert main(['montecarlo', '--ray', '--samples', '1', '--out', sys.argv[1]]) == 2\n")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "y.parquet")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "needs Ray, which is not installed here: pip install 'oclwarp[cluster]' (--ray)" in r.stderr
