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
from oclwarp.model import load_model, model_to_toml
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects, warm_up_kept_actors

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster():
    """A local Ray instance of two CPU slots, with the dashboard its state API needs."""
    ray.init(address="local", num_cpus=2, include_dashboard=True, log_to_driver=False, configure_logging=False)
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
    local = study(small, sets, tmp_path / "one.parquet", workers=1)
    capfd.readouterr()
    s = study(small, sets, tmp_path / "ray.parquet", workers=2, ray_address="local")
    assert not re.search(r" E \d+ \d+\] \S+\.cc:\d+", capfd.readouterr().err)
    assert s["complete"] and s["ray_engines"] == 2 and s["ray_engine_kind"] == "CPU"
    # where the time went: the engines' time in the batches is within two engines' span of them
    assert 0 < s["ray_in_engines_s"] <= 2 * s["ray_batches_s"] and s["ray_reference_s"] > 0
    assert s["ray_import_s"] >= 0 and s["ray_connect_s"] > 0
    # the new first engine's start-up, from the ask to its reference's end, within the study's wall
    split = [s[f"ray_engine_{k}_s"] for k in ("process", "imports", "context", "reference")]
    assert split[0] >= 0 and min(split[1:]) > 0 and sum(split) <= s["wall_s"]
    # each names the kernel layout its batches ran (the CPU's one: the fused kernel, a thread a block)
    assert local["engine_layouts"] == s["engine_layouts"] == ["fused:1:1"]
    one, on_ray = pq.read_table(tmp_path / "one.parquet").to_pydict(), pq.read_table(tmp_path / "ray.parquet").to_pydict()
    assert one == on_ray and on_ray["sample"] == list(range(8)) and "ok" in on_ray["status"]
    assert any(st != "ok" for st in on_ray["status"])
    cut = tmp_path / "cut.parquet"
    assert not study(small, sets, cut, workers=2, ray_address="local", stop_after_batches=2)["complete"]
    # the next study finds this driver's engines kept, with their processes (and their last
    # study's context, which a study of another spec replaces): the same rows
    pids = _kept_engine_pids()
    s = study(small, sets, cut, workers=2, ray_address="local")
    assert s["complete"] and s["batches_run_now"] == 2 and s["ray_actors_kept"] and "ray_engine_imports_s" not in s
    assert pq.read_table(cut).to_pydict() == one and _kept_engine_pids() == pids
    other = study(small, sets[:4], tmp_path / "faster.parquet", workers=2, ray_address="local", speed_m_s=85.0)
    assert other["ray_actors_kept"] and _kept_engine_pids() == pids
    assert pq.read_table(tmp_path / "faster.parquet").to_pydict()["local_peak_N"] != one["local_peak_N"][:4]
    # another shape of engines (one, not two) ends the kept ones and makes its own
    s = study(small, sets[:2], tmp_path / "one_engine.parquet", workers=1, ray_address="local")
    assert not s["ray_actors_kept"] and s["ray_engines"] == 1 and not set(_kept_engine_pids()) & set(pids)


def test_host_actors_prepare_the_in_process_table(small, tmp_path, cluster, monkeypatch):
    """A GPU study's shape on the CPU: one engine that prepares nothing and one host actor that
    prepares every batch, the first ones submitted beside the reference run (as a study in one
    process prepares them): the same rows as one process."""
    from oclwarp.study import cluster as cl

    monkeypatch.setattr(cl.RayRunner, "_shape", lambda self: (1, 1))
    submitted = []
    reference_run = cl.RayRunner.reference_run

    def spied(self):
        out = reference_run(self)
        submitted.append(self.host_queue.batches)
        return out

    monkeypatch.setattr(cl.RayRunner, "reference_run", spied)
    sets = sample_defects(small, 8, seed=4, dz=DzDistribution.parse("choice:-3,-5,-30"))
    study(small, sets, tmp_path / "one.parquet", workers=1)
    s = study(small, sets, tmp_path / "ray.parquet", workers=1, ray_address="local")
    assert s["complete"] and (s["ray_engines"], s["ray_host_actors"]) == (1, 1)
    assert submitted == [[0, 1, 2]]  # the engine's first batch and LOOKAHEAD_BATCHES (2) after it
    assert pq.read_table(tmp_path / "ray.parquet").to_pydict() == pq.read_table(tmp_path / "one.parquet").to_pydict()


def test_host_queue_gives_each_call_to_a_free_actor(cluster):
    """cluster.HostQueue: every batch's keys come back once, in order, in calls of SAMPLES_A_CALL;
    an actor that is slow gets fewer calls (a free slot takes the next), where fixed shares
    would have given both the same; a failing call is said by the take that waits on it."""
    from oclwarp.errors import ClusterError
    from oclwarp.study.cluster import HostQueue

    @ray.remote(num_cpus=0)
    class Host:
        def __init__(self, seconds):
            self.seconds, self.calls = seconds, 0

        def prepare(self, spec, keys):
            if "bad" in keys:
                raise ValueError("no such line")
            self.calls += 1
            time.sleep(self.seconds)
            return [(spec, k) for k in keys], time.time()

        def count(self):
            return self.calls

    hosts = [Host.remote(0.3), Host.remote(0.01)]
    q = HostQueue(hosts, "spec")
    batches = {k: [f"{k}-{i}" for i in range(15)] for k in range(2)}
    for k, keys in batches.items():
        q.submit(k, keys)
    assert q.batches == [0, 1]
    for k, keys in batches.items():
        refs, chunks = q.take(k)
        assert [key for c in chunks for key in c] == keys and all(len(c) <= HostQueue.SAMPLES_A_CALL for c in chunks)
        assert [r for part, _ in ray.get(refs) for r in part] == [("spec", key) for key in keys]
    slow, fast = ray.get([h.count.remote() for h in hosts])
    assert slow + fast == 16 and fast >= 12  # fixed shares: 8 each
    q.submit(2, ["bad"])
    refs, _ = q.take(2)
    with pytest.raises(ValueError):
        ray.get(refs)
    q.close()
    assert not q.thread.is_alive()
    with pytest.raises(ClusterError, match="host actors' queue failed"):
        broken = HostQueue([None], "spec")  # an actor without prepare: the thread fails giving it out
        broken.submit(0, ["a"])
        broken.take(0)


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


@ray.remote(num_cpus=0)
class Sleeper:  # no CPU slot: the module's kept engines may hold both
    def nap(self, s):
        time.sleep(s)
        return s


@ray.remote(num_cpus=0, max_restarts=-1, max_task_retries=-1)
class Crasher:
    def crash(self):
        os._exit(1)


def test_a_wait_on_actors_that_cannot_run_says_why(cluster, monkeypatch, caplog):
    """A driver waiting on its actors (`cluster.wait_watching`) says which cannot start (an actor
    asking for a GPU the cluster lacks waits to be created) and which die and restart, then
    returns the first result as ray.wait does; actors that run well are not reported, and what one
    wait told the next does not tell again."""
    from oclwarp.study import cluster as cl

    monkeypatch.setattr(cl, "WATCH_S", 0.3)

    pending = Sleeper.options(num_gpus=1).remote()
    well, crashing = Sleeper.remote(), Crasher.remote()
    crashing.crash.remote()
    try:
        with caplog.at_level("WARNING", logger="oclwarp.study.cluster"):
            ref = well.nap.remote(3.0)
            got, told = cl.wait_watching([ref], {pending: "1 GPU", well: "no slot"}, "the test")
            assert got == ref
            pend = [r.getMessage() for r in caplog.records if "waits to be created" in r.getMessage()]
            assert pend and "the test waited" in pend[0] and "1 x Sleeper waits to be created (no free slot of what " \
                "it asks: 1 GPU)" in pend[0], caplog.text
            caplog.clear()  # what a wait told, the next one does not tell again
            assert cl.wait_watching([well.nap.remote(1.0)], {pending: "1 GPU"}, "the test", told)[1] == told
            assert not caplog.records, caplog.text
            assert cl.wait_watching([well.nap.remote(2.0)], {well: "no slot", crashing: "no slot"}, "the test")
            assert any("Crasher" in r.getMessage() and "restart" in r.getMessage() for r in caplog.records), caplog.text
            assert not any("Sleeper" in r.getMessage() for r in caplog.records), caplog.text
    finally:
        for a in (pending, well, crashing):
            ray.kill(a, no_restart=True)


# a driver of its own (a fresh process) running a small study on the cluster at argv[2] with its
# actors kept; prints its summary's ray_ keys and the kept engines' processes
KEEPING_DRIVER = """
import json, sys
import ray
from oclwarp.model import load_model
from oclwarp.study import DzDistribution, StudySettings, run_study, sample_defects
from oclwarp.study.cluster import NAMESPACE, _named_actors
m = load_model("en50318", 3).with_element_length(1.0)
sets = sample_defects(m, 4, seed=2, dz=DzDistribution.parse("choice:-3,-6"))
s = run_study(m, sets, sys.argv[1], StudySettings(speed_m_s=80.0, batch=2, device="cpu", precision=64, progress=False,
                                                  workers=1, ray_address=sys.argv[2], ray_keep=True))
engines = [n for n in _named_actors() if "-engine-" in n]
pids = ray.get([ray.get_actor(n, namespace=NAMESPACE).pid.remote() for n in engines])
print("RESULT", json.dumps(dict(kept=s["ray_actors_kept"], reference_s=s["ray_reference_s"], pids=pids)))
"""


def _free_port() -> int:
    import socket

    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        return so.getsockname()[1]


def test_a_token_is_made_for_ray_start_where_there_is_none(tmp_path, monkeypatch):
    """A home without Ray's authentication token gets one (a fresh machine, where `ray start`
    would refuse to start a head); one that has a token keeps it."""
    from oclwarp.study import cluster as cl

    if subprocess.run([*cl.RAY_CLI, "get-auth-token", "--help"], capture_output=True).returncode:
        pytest.skip("this Ray has no authentication tokens")
    monkeypatch.setenv("HOME", str(tmp_path))
    for var in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        monkeypatch.delenv(var, raising=False)
    token = tmp_path / ".ray" / "auth_token"
    assert not token.exists()
    cl.ensure_auth_token()
    made = token.read_text()
    assert len(made.strip()) >= 32
    cl.ensure_auth_token()
    assert token.read_text() == made


def test_a_head_that_cannot_start_is_said_with_its_log(tmp_path):
    """cluster.start_head: a `ray start` that exits (here, an option it does not know) is a
    ClusterError naming the address, its exit and the end of its log, not a wait."""
    from oclwarp.study import cluster as cl

    port = _free_port()
    with open(tmp_path / "head.log", "w+") as log:
        with pytest.raises(ClusterError, match=rf"(?s)127\.0\.0\.1:{port} did not come up .*exited with .*no-such-option"):
            cl.start_head(port, f"/tmp/oclwarp-ray-{port}", "--no-such-option", log=log, wait_s=30)


def test_kept_actors_serve_the_next_driver_until_released(small, tmp_path):
    """On a running cluster (`ray start`), a driver's study with ray_keep leaves its engine up:
    the next driver, a process of its own, takes it up (the same process, its device and kernels,
    no start-up) and writes the same table; --ray-release ends it, and the driver after that
    starts its own; --ray-warm-up makes it with no study run, and the next driver's study takes it
    up."""
    import shutil

    from oclwarp.study import cluster as cl

    port = _free_port()
    # the head's files (its address for `ray.init()` on this machine among them) in a folder of its
    # own, not the one the module's local instance and its state API read; short: Ray's sockets are there
    temp = f"/tmp/oclwarp-ray-{port}"
    # (its token made first: the module's local instance made one, a machine on which this test runs alone has none)
    head = cl.start_head(port, temp, "--num-cpus=2")
    address = f"127.0.0.1:{port}"
    try:
        def driver(name):
            r = subprocess.run([sys.executable, "-c", KEEPING_DRIVER, str(tmp_path / name), address],
                               capture_output=True, text=True, timeout=240)
            assert r.returncode == 0, r.stderr[-3000:]
            return __import__("json").loads(next(line for line in r.stdout.splitlines()
                                                 if line.startswith("RESULT"))[7:])

        first, second = driver("a.parquet"), driver("b.parquet")
        assert not first["kept"] and second["kept"] and second["pids"] == first["pids"] and len(first["pids"]) == 1
        assert pq.read_table(tmp_path / "a.parquet").to_pydict() == pq.read_table(tmp_path / "b.parquet").to_pydict()

        def release():  # a process of its own: this one may have joined the module's local instance
            r = subprocess.run([sys.executable, "-m", "oclwarp", "montecarlo", "--ray", address, "--ray-release",
                                "--json"], capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stderr[-3000:]
            return __import__("json").loads(r.stdout)["released"]

        assert [n.rsplit("-", 2)[1:] for n in release()] == [["engine", "0"]]
        third = driver("c.parquet")
        assert not third["kept"] and third["pids"] != first["pids"]
        assert len(release()) == 1 and release() == []

        # a warm-up makes the kept actors and brings them up, running no study: the next driver's
        # study, the first on the cluster, takes them up
        model = tmp_path / "small.toml"
        model.write_text(model_to_toml(small))
        r = subprocess.run([sys.executable, "-m", "oclwarp", "montecarlo", "--ray", address, "--ray-warm-up",
                            "--model", str(model), "--speed", "288", "--device", "cpu", "--precision", "64",
                            "--workers", "1", "--json"], capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr[-3000:]
        warm = __import__("json").loads(r.stdout)
        assert not warm["ray_actors_kept"] and warm["ray_engines"] == 1 and warm["ray_warm_up_s"] > 0
        assert warm["ray_engine_imports_s"] > 0 and warm["ray_engine_reference_s"] > 0
        fourth = driver("d.parquet")
        assert fourth["kept"] and fourth["pids"] == warm["ray_engine_pids"]
        assert pq.read_table(tmp_path / "d.parquet").to_pydict() == pq.read_table(tmp_path / "a.parquet").to_pydict()
        assert len(release()) == 1
    finally:
        cl.stop_head(head)
        shutil.rmtree(temp, ignore_errors=True)


def test_bad_addresses_and_missing_ray_are_clear_errors(small, tmp_path):
    sets = sample_defects(small, 2, seed=1, dz=DzDistribution.parse("choice:-3"))
    with pytest.raises(ClusterError, match="ray_address 'nowhere' is out of range"):
        study(small, sets, tmp_path / "x.parquet", ray_address="nowhere")
    with pytest.raises(OptionError, match="record_samples with ray_address"):
        study(small, sets, tmp_path / "x.parquet", ray_address="local", record_samples=(0,))
    with pytest.raises(OptionError, match="ray_keep without ray_address"):
        study(small, sets, tmp_path / "x.parquet", ray_keep=True)
    with pytest.raises(ClusterError, match="ray_keep with ray_address local"):
        study(small, sets, tmp_path / "x.parquet", ray_address="local", ray_keep=True)
    with pytest.raises(OptionError, match="a warm-up needs ray_address"):
        warm_up_kept_actors(small, StudySettings(speed_m_s=80.0, device="cpu"))
    with pytest.raises(ClusterError, match="a warm-up with ray_address local"):
        warm_up_kept_actors(small, StudySettings(speed_m_s=80.0, device="cpu", ray_address="local"))
    assert not any(tmp_path.iterdir())
    # the engine and the plain command line import and run where Ray is missing
    code = ("import sys; sys.modules['ray'] = None\n"
            "from oclwarp import simulate, study, identify\n"
            "from oclwarp.cli import main\n"
            "assert main(['montecarlo', '--ray', '--samples', '1', '--out', sys.argv[1]]) == 2\n")
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "y.parquet")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "needs Ray, which is not installed here: pip install 'oclwarp[cluster]' (--ray)" in r.stderr
