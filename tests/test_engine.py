"""Issue 22: collect, encode and eval as datatrove shards (`--executor local --tasks N`): the same result, any N."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bad_inputs import truncate
from processes import descendants, running
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from raw_data import write_raw_dataset

from ldt.cli.main import main
from ldt.env.factory import draw_seeds

COLLECT = ["collect", "--behaviour", "random", "--behaviour", "pursuit:skill=0.7", "--episodes", "3", "--max-steps", "15",
           "--seed", "11", "--repo-id", "local/engine"]
EVAL = ["eval", "--policy", "pursuit:skill=0.6", "--episodes", "3", "--max-steps", "25", "--seed", "5"]


def data_columns(root: Path) -> pd.DataFrame:
    return pd.concat([pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)


def frames(root: Path) -> np.ndarray:
    ds = LeRobotDataset("local/engine", root=root)  # lerobot's own reader decodes the video
    return np.stack([ds[i]["observation.image"].numpy() for i in range(len(ds))])


def assert_same_frames(fa: np.ndarray, fb: np.ndarray) -> None:
    """The same frames in the same order. Bit-identical is the rule; but on a loaded machine libx264 was seen
    (4 of ~9 runs in one session, never on a quiet one) to encode some frames with other rounding: 2 to 8 of 45
    frames then decoded 39-62 dB from the other run's, where a shifted or wrong frame is ~15 dB off. That much is
    tolerated (every frame >= 35 dB from its twin), anything else fails; the encoder's cause is not yet found."""
    assert fa.shape == fb.shape
    for i in range(len(fa)):
        if not np.array_equal(fa[i], fb[i]):
            mse = float(((fa[i].astype(np.float64) - fb[i].astype(np.float64)) ** 2).mean())
            assert 10 * np.log10(1.0 / mse) >= 35, f"frame {i} differs by more than codec rounding"  # in [0, 1]


def assert_same_dataset(a: Path, b: Path) -> None:
    pd.testing.assert_frame_equal(data_columns(a), data_columns(b), check_exact=True)
    assert_same_frames(frames(a), frames(b))
    assert json.loads((a / "meta" / "ldt.json").read_text()) == json.loads((b / "meta" / "ldt.json").read_text())
    assert (a / "README.md").read_text() == (b / "README.md").read_text()


@pytest.fixture(scope="module")
def one_task(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("engine") / "one"
    assert main([*COLLECT, "--out", str(out), "--tasks", "1"]) == 0
    return out


@pytest.mark.slow
def test_collect_three_tasks_same_dataset_as_one(one_task, tmp_path):
    out = tmp_path / "three"
    assert main([*COLLECT, "--out", str(out), "--tasks", "3"]) == 0
    assert_same_dataset(one_task, out)
    cols = data_columns(out)
    seeds = draw_seeds(11, 3)
    by_ep = cols.groupby("episode_index").first()
    assert by_ep["seed"].tolist() == seeds  # episode i keeps seed i and policy i % P whatever N is
    assert by_ep["policy_index"].tolist() == [0, 1, 0]
    assert len(cols) == 45 and not (tmp_path / "three.shards").exists()


@pytest.mark.slow
def test_collect_tasks_same_dataset_as_in_process_pool(one_task, tmp_path):
    out = tmp_path / "pool"
    assert main([*COLLECT, "--out", str(out)]) == 0  # today's path: no datatrove
    assert_same_dataset(one_task, out)


@pytest.mark.slow
def test_collect_killed_task_rerun_keeps_finished_shards(one_task, tmp_path, capsys):
    out = tmp_path / "killed"
    logs = tmp_path / "logs"  # outside the shards folder, so it outlives the merge
    args = [*COLLECT, "--out", str(out), "--tasks", "3", "--workers", "1", "--logging-dir", str(logs)]
    cmd = [sys.executable, "-m", "ldt", *args]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    marker = logs / "completions" / "00000"
    deadline = time.time() + 120
    while not marker.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the command and its task, after shard 0 completed
    proc.wait()
    assert marker.exists() and not (out / "meta" / "info.json").exists()
    shard0 = tmp_path / "killed.shards" / "shard-00000"
    inode = (shard0 / "meta" / "info.json").stat().st_ino
    task0_log = (logs / "logs" / "task_00000.log").stat()

    # another plan is refused before anything is touched
    assert main([*COLLECT[:6], "4", *COLLECT[7:], "--out", str(out), "--tasks", "3", "--logging-dir", str(logs)]) == 2
    assert "another plan (meta, seeds differ)" in capsys.readouterr().err
    assert (shard0 / "meta" / "info.json").stat().st_ino == inode

    assert main(args) == 0  # the same command
    after = (logs / "logs" / "task_00000.log").stat()  # shard 0 did not run again (its completion marker)
    assert (after.st_ino, after.st_mtime_ns) == (task0_log.st_ino, task0_log.st_mtime_ns)
    assert sorted(p.name for p in (logs / "completions").iterdir()) == ["00000", "00001", "00002"]
    assert_same_dataset(one_task, out)  # nothing lost or duplicated


def test_eval_tasks_same_returns_per_seed(tmp_path):
    results = {}
    for name, extra in [("pool", []), ("one", ["--tasks", "1"]), ("three", ["--tasks", "3"])]:
        out = tmp_path / f"{name}.json"
        assert main([*EVAL, "--out", str(out), *extra]) == 0
        results[name] = json.loads(out.read_text())
        assert not (tmp_path / f"{name}.json.shards").exists()
    assert results["one"]["seeds"] == draw_seeds(5, 3)
    for name in ("one", "three"):
        assert results[name]["seeds"] == results["pool"]["seeds"]
        assert results[name]["returns"] == results["pool"]["returns"]
        assert results[name]["lengths"] == results["pool"]["lengths"]


@pytest.fixture(scope="module")
def raw_and_vae(tmp_path_factory):
    import torch

    from ldt.models.vae import VAEGAN, preset_config

    root = tmp_path_factory.mktemp("enc")
    raw = write_raw_dataset(root / "raw", episodes=3, steps=20, seed=2)
    torch.manual_seed(0)
    VAEGAN(preset_config("tiny")).save_pretrained(root / "vae")
    return raw, root / "vae"


@pytest.mark.slow
def test_encode_tasks_same_latent_dataset(raw_and_vae, tmp_path):
    raw, vae = raw_and_vae
    outs = {}
    for name, extra in [("whole", []), ("one", ["--tasks", "1"]), ("three", ["--tasks", "3", "--workers", "1"])]:
        outs[name] = tmp_path / name
        assert main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(outs[name]),
                     "--precision", "fp32", *extra]) == 0
    for name in ("one", "three"):
        pd.testing.assert_frame_equal(data_columns(outs["whole"]), data_columns(outs[name]), check_exact=True)
        assert not (tmp_path / f"{name}.shards").exists()
    lat = np.stack(data_columns(outs["three"])["observation.latent"].to_numpy())
    assert lat.shape == (60, VAEGAN_DIM(vae)) and np.isfinite(lat).all() and lat.std() > 0


def VAEGAN_DIM(vae: Path) -> int:
    from ldt.models.vae import VAEGAN

    return int(VAEGAN.from_pretrained(vae).latent_dim)


def test_encode_bad_shard_fails_whole_command_naming_it(raw_and_vae, tmp_path, capsys):
    raw, vae = raw_and_vae
    bad = tmp_path / "bad_raw"
    import shutil

    shutil.copytree(raw, bad)
    for mp4 in (bad / "videos").rglob("*.mp4"):
        truncate(mp4, 0.3)
    out = tmp_path / "lat"
    rc = main(["encode", "--dataset", str(bad), "--vae", str(vae), "--out", str(out), "--tasks", "3",
               "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2
    assert err.startswith("ldt encode: error: shard 0 of 3 (episodes 0-0): ") and "video" in err
    assert not out.exists()


def test_slurm_sbatch_script_names_ldt_job_and_resources(tmp_path):
    from ldt.collect.shards import CollectShard
    from ldt.engine import EngineOptions, make_executor, shard_pipeline

    opts = EngineOptions(executor="slurm", tasks=8, workers=4, cpus_per_task=2, gpus_per_task=1,
                         partition="gpu", time="01:30:00")
    job = CollectShard(["random"], draw_seeds(0, 8), 15, True, str(tmp_path / "x.shards"))
    ex = make_executor(opts, shard_pipeline(job, tmp_path / "errors"), 8, tmp_path / "logs", "ldt-collect-x")
    script = ex.get_launch_file_contents(ex.get_sbatch_args(8), "srun -l launch_pickled_pipeline executor.pik")
    for line in ["#SBATCH --job-name=ldt-collect-x", "#SBATCH --partition=gpu", "#SBATCH --cpus-per-task=2",
                 "#SBATCH --gres=gpu:1", "#SBATCH --time=01:30:00", "#SBATCH --array=0-7%4",
                 f"source {Path(sys.prefix) / 'bin' / 'activate'}", "launch_pickled_pipeline"]:
        assert line in script, (line, script)


def test_missing_engine_is_one_line_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main([*EVAL, "--executor", "ray"]) == 2
    assert capsys.readouterr().err.strip() == "ldt eval: error: --executor ray needs Ray: pip install 'ldt[ray]'"
    assert main([*EVAL, "--executor", "slurm"]) == 2
    assert "--executor slurm needs --partition" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path))  # no sbatch here
    assert main([*EVAL, "--executor", "slurm", "--partition", "cpu"]) == 2
    assert "--executor slurm needs Slurm's sbatch on PATH" in capsys.readouterr().err
    assert main([*EVAL, "--tasks", "4"]) == 2
    assert "--tasks 4 is more than the 3 episodes" in capsys.readouterr().err


_BUSY_LEADER = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from busy_shard import BusyShard
from ldt.engine import EngineOptions, run_shards
if __name__ == "__main__":
    out = Path(sys.argv[1])
    run_shards(EngineOptions(tasks=2, workers=2), BusyShard(str(out)), 2, out / "shards", out / "logs", "busy")
"""


def test_a_task_busy_in_a_c_call_dies_with_its_killed_leader(tmp_path):
    """CI, stop 43: a local executor's worker inside a long C call (a video write) cannot run the thread that
    watches its leader (it needs the GIL); it finished its shard seconds after a kill -9, racing the rerun. The
    kernel now kills it with the executor's forkserver, which exits with the leader."""
    leader = subprocess.Popen([sys.executable, "-c", _BUSY_LEADER, str(tmp_path), str(Path(__file__).parent)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(tmp_path.glob("busy-*.pid"))) < 2:
        time.sleep(0.2)
    workers = [int(p.read_text()) for p in tmp_path.glob("busy-*.pid")]
    assert len(workers) == 2, "the two busy tasks never started"
    time.sleep(0.5)  # both inside the regex
    os.kill(leader.pid, signal.SIGKILL)
    leader.wait()
    t0 = time.time()
    while time.time() - t0 < 5 and any(running(p) for p in workers):
        time.sleep(0.1)
    left = [p for p in workers if running(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, "a busy task outlived its killed leader"


@pytest.mark.slow
def test_a_killed_sharded_collect_leaves_no_worker_holding_its_out(tmp_path):
    """Issue 39: `kill -9 <leader pid>` of a 3-task collect left a forked worker holding the --out lock for minutes.
    Its workers now let go of the leader's lock at fork and exit once the leader is gone: the rerun starts at once
    and gives the same dataset as an uninterrupted run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    argv = [sys.executable, "-m", "ldt", *COLLECT, "--max-steps", "200", "--out", str(out), "--tasks", "3",
            "--workers", "2"]
    argv.remove("15")
    argv.remove("--max-steps")  # COLLECT's own 15 steps: a longer run, so the kill lands mid-collection
    leader = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    shards = out.with_name(out.name + ".shards")
    deadline = time.time() + 120
    while time.time() < deadline and not any(shards.glob("shard-*")):
        time.sleep(0.2)
    assert any(shards.glob("shard-*")), "the collection never started a shard"
    workers = descendants(leader.pid)
    assert workers, "the leader's task processes were not found"
    os.kill(leader.pid, signal.SIGKILL)
    leader.wait()
    t0 = time.time()
    # CI, stop 43: a forkserver worker outlived the kill by seconds and finished a shard the rerun was writing
    while time.time() - t0 < 10 and any(running(p) for p in workers):
        time.sleep(0.2)
    assert not [p for p in workers if running(p)], "a task process outlived its killed leader"
    rerun = argv[3:]
    assert main(rerun) == 0  # not refused: no worker kept the lock
    assert time.time() - t0 < 600
    reference = tmp_path / "reference"
    assert main([a if a != str(out) else str(reference) for a in rerun]) == 0
    assert_same_dataset(reference, out)
