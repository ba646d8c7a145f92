"""Issue 22: `ldt benchmark`'s cells as datatrove tasks (ldt.benchmark.cells): waves, the ledger, faults, Slurm, Ray.

The cells are real, cheap `ldt eval` commands (one random-policy episode of 20 steps each).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ldt.benchmark.cells import Cell, Ledger, execute
from ldt.benchmark.cells import CellError, check_failed, log_path, task_gpus, waves
from ldt.engine import EngineOptions
from ldt.core.errors import UsageError


def eval_cell(out: Path, cid: str, seed: int, deps: tuple[str, ...] = (), episodes: int = 1) -> Cell:
    return Cell(cid, ["eval", "--policy", "random", "--episodes", str(episodes), "--max-steps", "20", "--seed",
                      str(seed), "--workers", "1", "--force", "--out", str(out / "eval" / f"{cid}.json")], deps=deps)


def _cells(out: Path) -> list[Cell]:
    """a, b, and `bad` (refused: 0 episodes) in wave 1; c after a, d after a and b, e after bad; f after e."""
    return [eval_cell(out, "a", 1), eval_cell(out, "b", 2), eval_cell(out, "c", 3, ("a",)),
            eval_cell(out, "d", 4, ("a", "b")), eval_cell(out, "bad", 5, episodes=0),
            eval_cell(out, "e", 6, ("bad",)), eval_cell(out, "f", 7, ("e",))]


def _wave_dirs(out: Path, kind: str = "wave") -> dict[str, Path]:
    """cell id -> the datatrove logging folder of the wave (or pool) whose task ran it (from the executors' JSON)."""
    found = {}
    for d in sorted((out / "engine").glob(f"{kind}-*")):
        for cell in json.loads((d / "executor.json").read_text())["pipeline"][0]["cells"]:
            found[cell["id"]] = d
    return found


def test_waves_by_dependency_depth_heaviest_first(tmp_path):
    cells = _cells(tmp_path)
    cells[1].weight = 5.0
    got = [[c.id for c in w] for w in waves(cells, Ledger(tmp_path))]
    assert got == [["b", "a", "bad"], ["c", "d", "e"], ["f"]]
    (tmp_path / "cells" / "a.json").write_text(json.dumps({"cell": "a", "seconds": 1.0}))  # recorded: not a wave
    # c waits on nothing left: it joins wave 1
    assert [[c.id for c in w] for w in waves(cells, Ledger(tmp_path))] == [["b", "c", "bad"], ["d", "e"], ["f"]]
    loop = [Cell("x", ["eval"], deps=("y",)), Cell("y", ["eval"], deps=("x",))]
    with pytest.raises(UsageError, match="cycle"):
        waves(loop, Ledger(tmp_path / "loop"))


def test_only_dt_family_training_cells_get_the_training_gpus():
    opts = EngineOptions(gpus_per_task=0, gpus_per_train_task=2)
    for argv, gpus in [(["train", "dt", "--rtg-column", "x"], 2), (["train", "reinformer"], 2), (["train", "bc"], 2),
                       (["train", "d3rlpy-dt"], 0), (["train", "iql"], 0), (["train-lerobot", "act"], 0),
                       (["eval", "--policy", "dt"], 0), (["select-target"], 0)]:
        assert task_gpus(Cell("x", argv), opts) == gpus, argv


def test_benchmark_engine_options_are_checked_before_anything_runs(tmp_path, capsys):
    from ldt.cli.main import main

    base = ["benchmark", "--preset", "tiny", "--out", str(tmp_path / "b")]
    assert main([*base, "--executor", "slurm"]) == 2
    assert "--executor slurm needs --partition" in capsys.readouterr().err
    assert main([*base, "--gpus-per-train-task", "-1"]) == 2
    assert "--gpus-per-train-task must be 0 or more, got -1" in capsys.readouterr().err
    assert main([*base, "--tasks", "3"]) == 2  # the cells are the tasks
    assert not (tmp_path / "b").exists()


def test_the_pool_order_is_a_list_schedule_long_chains_first_and_topological():
    from ldt.benchmark.pool import pool_order

    # two workers: dt's long training, bc's shorter one, two short filtered ones; each with an eval after it
    cells = [Cell(f"train/{m}", ["train"], weight=w) for m, w in (("bc", 61), ("dt", 87), ("dt10", 22), ("bc10", 15))]
    cells += [Cell(f"eval/{m}", ["eval"], deps=(f"train/{m}",), weight=7) for m in ("dt", "bc", "dt10", "bc10")]
    order = [c.id for c in pool_order(cells, workers=2)]
    # dt and bc start at 0; at 61 bc's core takes the ready cell with the longest path left: dt10 (22 + 7), not
    # bc's eval (7)
    assert order[:3] == ["train/dt", "train/bc", "train/dt10"], order
    pos = {cid: i for i, cid in enumerate(order)}
    assert all(pos[d] < pos[c.id] for c in cells for d in c.deps), order  # a topological order
    assert sorted(order) == sorted(c.id for c in cells)
    # costs (estimated CPU-seconds) override the weights; an infinite weight leads what waits on it
    costs = {"train/bc": 200.0}
    assert [c.id for c in pool_order(cells, workers=1, costs=costs)][0] == "train/bc"
    first = [Cell("relabel", ["relabel"], weight=float("inf")), Cell("train/q", ["train"], deps=("relabel",),
                                                                     weight=5), Cell("x", ["eval"], weight=50)]
    assert [c.id for c in pool_order(first, workers=1)] == ["relabel", "x", "train/q"]


@pytest.mark.slow
def test_cells_run_in_one_pool_on_two_workers_and_a_rerun_trusts_the_ledger(tmp_path, capsys, monkeypatch):
    import ldt.benchmark.cells

    monkeypatch.setattr(ldt.benchmark.cells, "SAVE_EVERY_S", 0.5)
    out = tmp_path / "bench"
    cells, ledger, saves = _cells(out), Ledger(out), []
    failed = execute(cells, out, ledger, EngineOptions(workers=2), on_done=lambda: saves.append(1))
    assert failed == ["bad", "e", "f"]  # the failed cell and the two that waited on it, nothing else
    assert len(saves) > 1  # once after the pool, and while it ran
    recs = ledger.records()
    assert sorted(recs) == ["a", "b", "c", "d"]
    for cid, rec in recs.items():
        assert rec["argv"] == next(c.argv for c in cells if c.id == cid)
        assert 0 < rec["cpu_seconds"] <= 2 * rec["seconds"] + 1, rec  # the cell's own process tree, not its wave's
        assert json.loads((out / "eval" / f"{cid}.json").read_text())["episodes"] == 1
    # one executor for all, a task per cell; a cell started only after its dependencies were recorded
    where = _wave_dirs(out, "pool")
    assert len(set(where.values())) == 1 and sorted(where) == sorted("a b bad c d e f".split())
    for cid, deps in (("c", ("a",)), ("d", ("a", "b"))):
        started = ledger.path(cid).stat().st_mtime - recs[cid]["seconds"]  # its record is written as it ends
        assert all(ledger.path(d).stat().st_mtime <= started + 0.05 for d in deps), cid
    assert len(list((where["a"] / "completions").iterdir())) == 7  # every task completed, the refused ones too
    # the failing cell ran and left its log; its dependents never started (no log)
    assert "--episodes 0" in log_path(out, "bad").read_text()
    assert not log_path(out, "e").exists() and not log_path(out, "f").exists()
    with pytest.raises(CellError) as err:
        check_failed(out, failed)
    msg = str(err.value)
    # the cell's own error line is beside its log path (issue 39: "cell ... failed" alone sent you to the log)
    assert "\n" not in msg and msg.startswith("cell bad (exit 2: ldt eval: error: argument --episodes: must be >= 1")
    assert f"; see {log_path(out, 'bad')}) failed" in msg
    assert msg.endswith("2 cell(s) that depend on it did not run: e, f")
    printed = capsys.readouterr().out
    assert "[benchmark] bad: FAILED (exit 2)" in printed and "[benchmark] e: not run, bad has no record" in printed

    # a rerun: the ledger decides. `a` lost its record (datatrove's marker for its rank still there): it runs
    # again; the others keep theirs (their markers removed, as a kill before datatrove wrote them would)
    mtimes = {c: ledger.path(c).stat().st_mtime_ns for c in "bcd"}
    ledger.path("a").unlink()
    shutil.rmtree(where["c"] / "completions")
    assert execute(cells, out, ledger, EngineOptions(workers=2)) == ["bad", "e", "f"]
    printed = capsys.readouterr().out
    assert sorted(re.findall(r"\[benchmark\] (\w+): done in an earlier run, skipped", printed)) == ["b", "c", "d"]
    assert {c: ledger.path(c).stat().st_mtime_ns for c in "bcd"} == mtimes  # not redone
    assert ledger.done("a") and "[benchmark] a: finished in" in printed


def test_a_lost_task_is_one_line_not_a_silent_skip(tmp_path):
    """A task that died without a record or a failure (a lost node) stops the command before the next wave."""
    from ldt.benchmark.cells import _check_finished

    out = tmp_path / "bench"
    cell = eval_cell(out, "a", 1)
    with pytest.raises(CellError, match=r"the task\(s\) of cell\(s\) a did not complete .* rerun the same command"):
        _check_finished([cell], out, Ledger(out), out / "engine" / "wave-w00")


# ---- Slurm: sbatch, squeue and scontrol stand-ins; the submitted arrays then run here, one task at a time ----
FAKE_SBATCH = """#!/bin/bash
n=$(( $(cat "$FAKE_SLURM/n" 2>/dev/null || echo 100) + 1 )); echo $n > "$FAKE_SLURM/n"
cp "${@: -1}" "$FAKE_SLURM/job-$n.sh"; echo "$@" > "$FAKE_SLURM/job-$n.args"
echo "Submitted batch job $n"
"""


@pytest.fixture
def fake_slurm(tmp_path, monkeypatch):
    bin_dir, state = tmp_path / "bin", tmp_path / "slurm"
    bin_dir.mkdir()
    state.mkdir()
    for name, text in [("sbatch", FAKE_SBATCH), ("squeue", '#!/bin/bash\ncat "$FAKE_SLURM/live" 2>/dev/null\n'),
                       ("scontrol", "#!/bin/bash\necho localhost\n")]:
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SLURM", str(state))
    return state


def _arrays(state: Path) -> list[tuple[int, str, str]]:
    """(job id, sbatch script, sbatch arguments) of every submitted array, in submission order."""
    jobs = sorted(int(p.stem.split("-")[1]) for p in state.glob("job-*.sh"))
    arrays = [(j, (state / f"job-{j}.sh").read_text(), (state / f"job-{j}.args").read_text()) for j in jobs]
    return [a for a in arrays if "launch_pickled_pipeline" in a[1]]  # not datatrove's stats-merge jobs


def _run_array(script: str) -> None:
    """What Slurm would do with one array: each task runs the pickled executor with its SLURM_ARRAY_TASK_ID."""
    pik = re.search(r"launch_pickled_pipeline (\S+)", script).group(1)
    n = int(re.search(r"#SBATCH --array=0-(\d+)", script).group(1)) + 1
    tool = str(Path(sys.executable).with_name("launch_pickled_pipeline"))
    for i in range(n):
        env = {**os.environ, "SLURM_ARRAY_TASK_ID": str(i), "SLURM_NODELIST": "localhost", "HF_HUB_OFFLINE": "1"}
        subprocess.run([tool, pik], env=env, check=True, capture_output=True, timeout=300)


@pytest.mark.slow
def test_slurm_submits_a_wave_per_array_afterany_and_gpus_for_dt_training(tmp_path, fake_slurm, capsys):
    out = tmp_path / "bench"
    train = Cell("train/dt/seed0", ["train", "dt", "--dataset", str(tmp_path / "missing"), "--out",
                                    str(out / "runs" / "dt" / "seed0"), "--steps", "1"])
    cells = [eval_cell(out, "a", 1), train, eval_cell(out, "eval/dt/seed0", 2, (train.id,)),
             eval_cell(out, "c", 3, ("a",))]
    opts = EngineOptions(executor="slurm", workers=2, partition="cpu", time="00:30:00", gpus_per_train_task=1)
    ledger = Ledger(out)
    assert execute(cells, out, ledger, opts) is None  # submitted
    arrays = _arrays(fake_slurm)
    assert len(arrays) == 3  # wave 1's GPU array (the DT), wave 1's CPU array (a), wave 2 (c, eval/dt)
    (gpu_id, gpu, gpu_args), (cpu_id, cpu, cpu_args), (_, last, last_args) = arrays
    assert "#SBATCH --gres=gpu:1" in gpu and "#SBATCH --array=0-0%1" in gpu and "--dependency" not in gpu_args
    assert "gres" not in cpu and f"--dependency=afterany:{gpu_id}" in cpu_args
    assert "gres" not in last and "#SBATCH --array=0-1%2" in last and f"--dependency=afterany:{cpu_id}" in last_args
    for script in (gpu, cpu, last):
        assert "#SBATCH --partition=cpu" in script and "#SBATCH --time=00:30:00" in script
    assert json.loads((out / "engine" / "slurm.json").read_text())["jobs"] == [str(a[0]) for a in arrays]
    assert "rerun the same command once they are done" in capsys.readouterr().out

    # a rerun while the jobs are queued is refused in one line
    (fake_slurm / "live").write_text(f"{cpu_id}_0\n")
    with pytest.raises(UsageError, match=f"Slurm job\\(s\\) {cpu_id} of an earlier submission are still queued"):
        execute(cells, out, ledger, opts)
    (fake_slurm / "live").unlink()

    for _, script, _ in arrays:  # the arrays run, in their dependency order
        _run_array(script)
    assert sorted(ledger.records()) == ["a", "c"]  # the DT failed (no dataset); its eval did not run
    assert not log_path(out, "eval/dt/seed0").exists()
    assert execute(cells, out, ledger, opts) is None  # the rerun names the failure and resubmits what is left
    printed = capsys.readouterr().out
    assert "the earlier Slurm run left: cell train/dt/seed0 (exit 2" in printed  # its error line may follow
    assert re.findall(r"\[benchmark\] (\w+): done in an earlier run", printed) == ["a", "c"]
    again = _arrays(fake_slurm)[3:]
    assert len(again) == 2 and "#SBATCH --gres=gpu:1" in again[0][1] and "gres" not in again[1][1]


# ---- Ray: a real local cluster (a head node with two CPUs), the two-cell wave spread over it ----
@pytest.mark.slow
def test_a_killed_attempts_cpu_counts_when_its_cell_finishes_later(tmp_path):
    """The study is stopped by killing its process group: no exit status, no rusage. The attempt's sampled
    CPU-seconds (OUT/engine/attempts/) still count in the record of the run that finishes the cell."""
    import pickle
    import signal
    import time

    from ldt.benchmark.cells import run_one

    out = tmp_path / "bench"
    long = eval_cell(out, "a", 1, episodes=20)
    long.argv[long.argv.index("--max-steps") + 1] = "1000"
    code = ("import sys, pickle; import ldt.benchmark.attempts as a; a.ATTEMPT_POLL_S = 0.2; import ldt.benchmark.cells as b; "
            "b.run_one(pickle.loads(bytes.fromhex(sys.argv[1])), b.Path(sys.argv[2]))")
    proc = subprocess.Popen([sys.executable, "-c", code, pickle.dumps(long).hex(), str(out)], start_new_session=True)
    attempts = out / "engine" / "attempts" / "a.json"
    deadline = time.time() + 120
    while time.time() < deadline and not (attempts.is_file() and json.loads(attempts.read_text())["current"] > 1.0):
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(100):  # its cell's own `ldt eval` (a grandchild) may still be dying on a loaded machine
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    killed = json.loads(attempts.read_text())["current"]
    assert killed > 1.0 and not Ledger(out).done("a")
    run_one(eval_cell(out, "a", 1), out)  # the rerun finishes the cell
    rec = Ledger(out).records()["a"]
    assert rec["earlier_attempts_cpu_seconds"] == [killed]
    assert rec["cpu_seconds"] > killed and not attempts.exists()
    # a failed attempt's exact CPU counts too
    run_one(eval_cell(out, "bad", 5, episodes=0), out)
    assert json.loads((out / "engine" / "attempts" / "bad.json").read_text())["earlier"][0] > 0
