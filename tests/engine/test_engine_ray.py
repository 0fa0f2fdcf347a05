"""`palmcast run --executor ray` on a two-node Ray cluster simulated on this machine.

The cluster is small on purpose (one CPU and the minimum object store per node): the
machine is shared, and the tasks exchange only job descriptions and result lines.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from base_project import write_base
from engine_helpers import cli, counts, env, run, write, write_spec
from ray.cluster_utils import Cluster

from palmcast.engine.store import Store
from palmcast.engine.verify import verify_artifact

OBJECT_STORE = 80 * 1024**2  # Ray's minimum is 75 MiB


@pytest.fixture(scope="module")
def cluster():
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": OBJECT_STORE, "include_dashboard": False})
    c.add_node(num_cpus=1, object_store_memory=OBJECT_STORE)
    c.wait_for_nodes()
    yield c
    c.shutdown()


def ray_run(root: Path, cluster: Cluster, *args: str) -> dict:
    return run(root, "--executor", "ray", "--address", cluster.address, *args)


def manifests(root: Path) -> dict[str, dict]:
    """Every artifact's manifest, less what differs between any two runs (run id, times, host, pid, log,
    the output files' mtimes)."""
    st = Store(root)
    out = {}
    for k in st.keys():
        m = st.manifest(k)
        for f in ("run", "started", "ended", "duration_s", "host", "pid", "log", "mtimes"):
            m.pop(f, None)
        out[k] = m
    return out


def test_ray_and_local_give_identical_keys_digests_and_manifests(tmp_path, cluster):
    local, remote = tmp_path / "local", tmp_path / "ray"
    for root in (local, remote):
        root.mkdir()
        write_base(root)
    a = run(local, "-j", "2")
    b = ray_run(remote, cluster)
    assert a["_code"] == 0 and b["_code"] == 0, a["_err"] + b["_err"]
    assert (a["executor"], b["executor"]) == ("local", "ray")
    ma, mb = manifests(local), manifests(remote)
    # each manifest records its builder's environment: Ray runs a task of num_cpus=1 with OMP_NUM_THREADS=1
    assert {m["platform"]["env"].pop("OMP_NUM_THREADS", None) for m in mb.values()} == {"1"}
    for m in ma.values():
        m["platform"]["env"].pop("OMP_NUM_THREADS", None)
    assert ma == mb  # keys, output digests, components, params, the platform
    assert {n: (s["action"], s["key"], sorted(s["units"])) for n, s in a["stages"].items()} == \
           {n: (s["action"], s["key"], sorted(s["units"])) for n, s in b["stages"].items()}
    assert json.loads((local / "artifacts/latest/smoke.json").read_text()).keys() == \
           json.loads((remote / "artifacts/latest/smoke.json").read_text()).keys()
    for unit in b["stages"]["shardy"]["units"].values():  # logs come back to the driver's tree
        assert "[palmcast]" in (remote / unit["log"]).read_text()
    assert ray_run(remote, cluster)["stages"]["gen"]["action"] == "reused"


# The stage kills its own worker process the first time it runs (mid-task: after writing part
# of its output), as the kernel's OOM killer or a lost node would.
DIES_ONCE = """
import os, signal

def run(ctx):
    marker = os.path.join(os.environ["PALMCAST_ROOT"], "attempts.log")
    first = not os.path.exists(marker)
    with open(marker, "a") as f:
        f.write(ctx.name + "\\n")
    ctx.outputs["out"].write_text("half")
    if first:
        os.kill(os.getpid(), signal.SIGKILL)
    ctx.outputs["out"].write_text(ctx.name + " done")
"""


def dies_once(root: Path) -> Path:
    write_spec(root, {"profiles": {"smoke": {}}, "stages": {
        "fragile": {"entry": "stages/s.py", "outputs": ["out"]},
        "after": {"entry": "stages/ok.py", "inputs": {"x": "fragile.out"}, "outputs": ["out"]},
    }})
    write(root, "stages/s.py", DIES_ONCE)
    write(root, "stages/ok.py", "def run(ctx):\n    ctx.outputs['out'].write_text(ctx.inputs['x'].read_text() + '!')\n")
    return root


def attempts(root: Path) -> int:
    p = root / "attempts.log"
    return len(p.read_text().split()) if p.exists() else 0


def assert_nothing_half_written(root: Path) -> None:
    st = Store(root)
    for k in st.keys():
        assert verify_artifact(st, k) == [], k
    assert not list((root / "artifacts" / ".tmp").glob("*"))


def test_worker_killed_mid_task_is_retried(tmp_path, cluster):
    root = dies_once(tmp_path)
    rec = ray_run(root, cluster, "--retries", "1")
    assert rec["_code"] == 0, rec["_err"]
    assert attempts(root) == 2
    assert (root / "artifacts/latest/smoke/after/out").read_text() == "fragile done!"
    assert_nothing_half_written(root)


def test_retry_budget_zero_fails_with_one_line_and_a_rerun_completes(tmp_path, cluster):
    root = dies_once(tmp_path)
    code, out, err = cli(root, "run", "-q", "--executor", "ray", "--address", cluster.address, "--retries", "0")
    assert code == 1, err
    said = [ln for ln in err.splitlines() if ln.startswith("palmcast:")]
    assert len(said) == 1 and said[0].startswith("palmcast: stage fragile failed: its Ray worker died"), err
    assert "--retries 0" in said[0] and "Traceback" not in err
    assert attempts(root) == 1
    st = Store(root)
    assert st.keys() == []  # the half-written output was not published
    assert_nothing_half_written(root)
    rec = json.loads(sorted((root / "runs").glob("*.json"))[-1].read_text())
    assert rec["status"] == "failed" and rec["stages"]["after"]["action"] == "skipped"
    rec = ray_run(root, cluster, "--retries", "0")
    assert rec["_code"] == 0, rec["_err"]
    assert attempts(root) == 2
    assert (root / "artifacts/latest/smoke/after/out").read_text() == "fragile done!"


SLOW = """
import os, time

def run(ctx):
    with open(os.path.join(os.environ["PALMCAST_ROOT"], "counts.log"), "a") as f:
        f.write(ctx.name + "\\n")
    time.sleep(ctx.params["sleep"])
    while ctx.params.get("hold") and not os.path.exists(os.path.join(os.environ["PALMCAST_ROOT"], "go")):
        time.sleep(0.02)  # held until the test writes go
    src = ctx.inputs["x"].read_text() if "x" in ctx.inputs else ""
    ctx.outputs["out"].write_text(src + ctx.name + ";")
"""


def slow_project(root: Path, sleep: float, hold_first: bool = False) -> Path:
    """a -> b, a -> c[u], c[v]; c[u] -> d; every stage sleeps ``sleep`` s (``a``, with ``hold_first``,
    then holds until the file ``go`` appears)."""
    first = {"sleep": sleep, "hold": True} if hold_first else {"sleep": sleep}
    write_spec(root, {
        "profiles": {"smoke": {"params": {"p": {"sleep": sleep}, "first": first}}},
        "stages": {
            "a": {"entry": "stages/s.py", "params": "first", "outputs": ["out"]},
            "b": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "a.out"}, "outputs": ["out"]},
            "c": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "a.out"}, "outputs": ["out"], "foreach": ["u", "v"]},
            "d": {"entry": "stages/s.py", "params": "p", "inputs": {"x": "c[u].out"}, "outputs": ["out"]},
        },
    })
    write(root, "stages/s.py", SLOW)
    return root


def _lock_waited_on(root: Path) -> bool:
    """Whether a process is blocked in flock(2) on one of the store's key locks (/proc/locks: '->')."""
    inodes = {str(p.stat().st_ino) for p in (root / "artifacts" / ".locks").glob("*.lock")}
    with open("/proc/locks") as f:
        return any("->" in ln.split() and ln.split()[-3].split(":")[-1] in inodes for ln in f)


@pytest.mark.timeout(300)  # a hang guard, not a measurement
def test_concurrent_local_and_ray_runs_build_each_key_once(tmp_path, cluster):
    root = slow_project(tmp_path, 0.2, hold_first=True)
    cmd = [sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "--json", "-q"]
    remote = subprocess.Popen([*cmd, "--executor", "ray", "--address", cluster.address], env=env(),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while counts(root).get("a", 0) < 1:  # rendezvous: the Ray run is building a (and holds its lock)
            assert remote.poll() is None, remote.communicate()
            time.sleep(0.02)
        # the local run plans every stage and meets a mid-build: its worker for a waits on a's lock
        # (the kernel lists the blocked flock in /proc/locks) before a is let go
        local = subprocess.Popen([*cmd, "-j", "2"], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while not _lock_waited_on(root):
            assert local.poll() is None, local.communicate()
            time.sleep(0.02)
    finally:
        (root / "go").write_text("")
    results = [p.communicate() for p in (local, remote)]
    assert local.returncode == 0 and remote.returncode == 0, results[0][1] + results[1][1]
    assert counts(root) == {"a": 1, "b": 1, "c[u]": 1, "c[v]": 1, "d": 1}
    records = [json.loads(out)["stages"] for out, _ in results]
    # the local run planned a (not built yet), waited for the Ray run's build, then reused it
    assert records[0]["a"]["action"] == "reused" and records[0]["a"]["reason"] != "up to date"
    for stage in ("a", "b", "c[u]", "c[v]", "d"):
        assert sum(r[stage]["action"] == "built" for r in records) == 1, stage
    assert (root / "artifacts/latest/smoke/d/out").read_text() == "a;c[u];d;"


def test_gpu_stage_on_a_cluster_without_gpus_is_refused_at_planning(tmp_path, cluster):
    root = slow_project(tmp_path, 0)
    spec = (root / "pipeline.yaml").read_text().replace("  d:\n", "  d:\n    resources: {gpus: 1, memory_gb: 1}\n")
    (root / "pipeline.yaml").write_text(spec)
    code, out, err = cli(root, "run", "--executor", "ray", "--address", cluster.address)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0] == (f"palmcast: stage d needs 1 CPU, 1 GPU, 1 GiB memory per unit (resources: in pipeline.yaml) but the "
                        f"Ray cluster at {cluster.address} cannot place it: it has no GPU; lower the stage's resources "
                        "or add a node that has them")
    assert counts(root) == {}  # refused before anything ran
    assert cli(root, "run", "-q")[0] == 0  # the local executor runs it (resources are for clusters)


def test_a_cuda_device_on_a_cluster_without_gpus_is_refused_at_planning(tmp_path, cluster):
    """train.device=cuda: the stage reserves a GPU (checked while planning), and no node has one."""
    root = slow_project(tmp_path, 0)
    spec = yaml.safe_load((root / "pipeline.yaml").read_text())
    spec["profiles"]["smoke"]["params"]["p"]["device"] = "auto"
    spec["stages"]["d"].update(resources={"gpus": 1}, types={"sleep": "float >= 0", "device": "device"})
    write_spec(root, spec)
    code, _, err = cli(root, "run", "--executor", "ray", "--address", cluster.address, "--set", "p.device=cuda")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("palmcast: stage d needs 1 CPU, 1 GPU per unit") and "it has no GPU" in lines[0], lines[0]
    assert counts(root) == {}  # refused before anything ran
    assert not (root / "runs").exists() or not list((root / "runs").glob("*.json"))


@pytest.mark.slow
@pytest.mark.timeout(180)  # a hang guard, not a measurement
def test_ctrl_c_cancels_the_ray_tasks(tmp_path, cluster):
    root = slow_project(tmp_path, 0, hold_first=True)  # a holds until go, which never comes
    proc = subprocess.Popen([sys.executable, "-m", "palmcast.engine", "-C", str(root), "run", "--executor", "ray",
                             "--address", cluster.address], env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        building = root / "artifacts" / ".tmp"
        while counts(root).get("a", 0) < 1:  # rendezvous: a is building (its .tmp exists from before the stage)
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        assert any(building.iterdir())
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate()
        assert proc.returncode == 130, out + err
        assert "interrupted" in err
        assert not list(building.glob("*"))  # the cancelled task removed its temporary build
        rec = json.loads(sorted((root / "runs").glob("*.json"))[-1].read_text())
        assert rec["status"] == "interrupted" and rec["stages"]["a"]["action"] == "interrupted"
        # the task is gone, not left sleeping on the cluster: its key's lock is free again
        from filelock import FileLock

        lock = FileLock(str(root / "artifacts" / ".locks" / f"{rec['stages']['a']['key']}.lock"))
        lock.acquire()  # blocks while a task holds it (the test's timeout is the hang guard)
        lock.release()
    finally:  # a failure leaves no task holding on the cluster
        (root / "go").write_text("")
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.timeout(60)  # a hang guard: not Ray's minutes of retrying (no wall time is asserted)
def test_unreachable_address_is_one_line_and_fast(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens at once this closes
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    root = slow_project(tmp_path, 0)
    code, out, err = cli(root, "run", "--executor", "ray", "--address", f"127.0.0.1:{port}")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"palmcast: --address 127.0.0.1:{port}: nothing answers at 127.0.0.1:{port}"), err
    code, out, err = cli(root, "run", "--executor", "ray", "--address", "headnode")
    assert code == 2 and "expected HOST:PORT" in err
    assert counts(root) == {}


@pytest.mark.skipif(not {"avx2", "fma"} <= set(__import__("palmcast.engine.platform_info", fromlist=["x"]).cpuinfo()[1]),
                    reason="the kernel cap applies to CPUs with AVX2 and FMA")
def test_a_ray_node_applies_the_kernel_cap_for_its_own_cpu(tmp_path, cluster, monkeypatch):
    """The cluster started without the cap's variables: the task sets them on its node, and the manifest
    records the node's own environment."""
    from palmcast.engine.kernels import X86_64_V3

    for k in X86_64_V3:
        monkeypatch.delenv(k, raising=False)
    write_spec(tmp_path, {"default_profile": "smoke", "profiles": {"smoke": {"params": {"p": {"keys": sorted(X86_64_V3)}}}},
                          "stages": {"probe": {"entry": "stages/probe.py", "params": "p", "outputs": ["out"]}}})
    write(tmp_path, "stages/probe.py", """
        import json, os

        def run(ctx):
            d = ctx.outputs["out"]
            d.mkdir()
            (d / "env.json").write_text(json.dumps({k: os.environ.get(k) for k in ctx.params["keys"]}))
    """)
    rec = ray_run(tmp_path, cluster, "--kernels", "x86-64-v3")
    assert rec["_code"] == 0, rec["_err"]
    key = rec["stages"]["probe"]["key"]
    art = Store(tmp_path).path(key)
    assert json.loads((art / "out" / "env.json").read_text()) == X86_64_V3
    assert {k: v for k, v in Store(tmp_path).manifest(key)["platform"]["env"].items() if k in X86_64_V3} == X86_64_V3
