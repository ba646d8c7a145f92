"""Issue 22: `--executor ray` on a real two-node Ray cluster started here (`ray start` twice, one CPU each), and the
benchmark's cells on a local Ray instance. Every Ray test lives in this file, so `pytest -n 2` (one file per worker
at a time, tests/conftest.py) never runs two Ray clusters at once: one test's `ray stop --force` would end both."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_engine import COLLECT, EVAL, assert_same_dataset

from test_benchmark_engine import _wave_dirs

from ldt.benchmark.cells import Ledger
from ldt.cli.main import main

ray = pytest.importorskip("ray", reason="the Ray tests need ldt[ray] (scripts/setup.sh installs it)")
psutil = pytest.importorskip("psutil")
RAY = str(Path(sys.executable).with_name("ray"))


def _raylets() -> set[int]:
    return {p.pid for p in psutil.process_iter(["name"]) if p.info["name"] == "raylet"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# first in the file: the local Ray instance `--executor ray` starts with no cluster running, before the module's
# two-node cluster is started
_WAVE = """
import json, sys
from pathlib import Path
sys.path.insert(0, {tests!r})
import ray
from test_benchmark_engine import eval_cell
from ldt.benchmark.cells import Ledger, execute
from ldt.engine import EngineOptions
out = Path({out!r})
failed = execute([eval_cell(out, "a", 1), eval_cell(out, "b", 2)], out, Ledger(out),
                 EngineOptions(executor="ray", workers=2, mem_per_cpu_gb=0.5))
print(json.dumps({{"failed": failed, "cpus": ray.cluster_resources().get("CPU")}}))
"""


def _python(code: str, timeout: float = 240) -> subprocess.CompletedProcess | None:
    """`python -c CODE` as `_ldt` runs ldt: its own process group, killed whole after `timeout` (then None)."""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


# first in the file: the local Ray instance `--executor ray` starts with no cluster running, before the module's
# two-node cluster is started; in a process of its own (a driver of its own, killed whole if Ray hangs: `_ldt`)
def test_a_two_cell_wave_runs_on_ray(tmp_path, monkeypatch):
    assert os.environ.get("RAY_AUTH_TOKEN")  # one for the whole session (tests/conftest.py): Ray reads it once
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # no cluster: `--executor ray` starts a local instance
    for attempt in ("bench", "bench-again"):  # one more try after the upstream hang (_ldt), never after a failure
        out = tmp_path / attempt
        res = _python(_WAVE.format(tests=str(Path(__file__).parent), out=str(out)))
        if res is not None:
            break
    assert res is not None, "a two-cell wave on Ray hung twice"
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["failed"] == [] and got["cpus"] == os.cpu_count()  # as ray.init() starts a local instance
    recs = Ledger(out).records()
    assert sorted(recs) == ["a", "b"] and all(r["cpu_seconds"] > 0 for r in recs.values())
    (wave,) = set(_wave_dirs(out).values())
    logs = "".join(p.read_text() for p in (wave / "logs").glob("task_*.log"))
    assert "ldt benchmark cell a runs on" in logs and "ldt benchmark cell b runs on" in logs
    assert json.loads((wave / "executor.json").read_text())["tasks"] == 2


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head node and a worker node on this machine; `ray stop` on the way out, whatever happened."""
    port = _free_port()
    before = _raylets()
    try:
        subprocess.run([RAY, "start", "--head", f"--port={port}", "--num-cpus=1", "--include-dashboard=false",
                        "--disable-usage-stats"], check=True, capture_output=True, timeout=120)
        head = _raylets() - before
        subprocess.run([RAY, "start", f"--address=127.0.0.1:{port}", "--num-cpus=1", "--disable-usage-stats"],
                       check=True, capture_output=True, timeout=120)
        (worker,) = _raylets() - before - head
        yield {"address": f"127.0.0.1:{port}", "worker_raylet": worker}
    finally:
        if ray.is_initialized():
            ray.shutdown()
        subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120)


def _ldt(argv: list[str], timeout: float = 240) -> subprocess.CompletedProcess | None:
    """`ldt ARGV` in its own process group, killed whole if it outlives `timeout` (then None): a Ray driver that hangs
    is ended (its job's actors die with it), and the suite goes on. Seen here twice, in datatrove's Ray executor: a
    shard finished ("Processing done") but its result never reached the actor, which runs the rank in a forked
    `multiprocess` pool (`RankWorker.run_for_rank`), and the driver waited forever."""
    return _python(f"import sys; from ldt.cli.main import main; sys.exit(main({argv!r}))", timeout)


def _ray_args(cluster, logs: Path) -> list[str]:
    return ["--executor", "ray", "--ray-address", cluster["address"], "--tasks", "2", "--workers", "2",
            "--mem-per-cpu-gb", "0.5", "--logging-dir", str(logs)]


def _nodes_of(logs: Path) -> set[str]:
    text = "".join(p.read_text() for p in (logs / "logs").glob("task_*.log"))
    return set(re.findall(r"ray node ([0-9a-f]+)", text))


@pytest.mark.slow
def test_ray_collect_spread_over_both_nodes_same_dataset(cluster, tmp_path):
    one = tmp_path / "one"
    assert main([*COLLECT, "--out", str(one), "--tasks", "1"]) == 0
    for attempt in ("ray", "ray-again"):  # one more try after the upstream hang (_ldt), never after a failure
        out, logs = tmp_path / attempt, tmp_path / f"{attempt}-logs"
        res = _ldt([*COLLECT, "--out", str(out), *_ray_args(cluster, logs)])
        if res is not None:
            break
    assert res is not None, "ldt collect on Ray hung twice"
    assert res.returncode == 0, res.stderr[-2000:]
    assert len(_nodes_of(logs)) == 2  # one shard on each node
    assert_same_dataset(one, out)


def _kill_worker_node_once_busy(raylet_pid: int, logs: Path, killed: list) -> None:
    """Kill the worker node's raylet and everything under it once a shard runs there: once a task's log names a
    process of that node (`ldt.engine` logs it when the shard starts). A RankWorker process alone is too early: killed
    while datatrove still places its actor (before `run_for_rank`), the executor waits forever (its submit thread
    dies with the error and never completes the task's future)."""
    deadline = time.time() + 90
    raylet = psutil.Process(raylet_pid)
    while time.time() < deadline:
        ours = {p.pid for p in raylet.children(recursive=True)}
        text = "".join(p.read_text(errors="replace") for p in (logs / "logs").glob("task_*.log"))
        if any(int(pid) in ours for pid in re.findall(r"runs on host \S+ pid (\d+)", text)):
            time.sleep(1.0)  # mid-episode
            for p in [raylet, *raylet.children(recursive=True)]:
                try:
                    p.kill()
                except psutil.NoSuchProcess:
                    pass
            killed.append(time.time())
            return
        time.sleep(0.05)


@pytest.mark.slow
def test_ray_eval_survives_worker_node_killed_mid_run(cluster, tmp_path, capsys):
    ref = tmp_path / "local.json"
    assert main([*EVAL, "--out", str(ref)]) == 0
    out, logs = tmp_path / "ray.json", tmp_path / "ray-logs"
    killed: list = []
    killer = threading.Thread(target=_kill_worker_node_once_busy, args=(cluster["worker_raylet"], logs, killed))
    killer.start()
    first = _ldt([*EVAL, "--out", str(out), *_ray_args(cluster, logs)])
    killer.join()
    assert first is not None, "ldt eval on Ray hung after its worker node was killed"
    assert killed, "the worker node never ran a shard"
    # datatrove resubmits a task whose actor died (RayActorError) on the node that is left
    assert first.returncode == 0, first.stderr[-2000:]
    a, b = json.loads(ref.read_text()), json.loads(out.read_text())
    assert b["seeds"] == a["seeds"] and b["returns"] == a["returns"] and b["lengths"] == a["lengths"]
