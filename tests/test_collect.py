"""`ldt collect`: the raw dataset contract, read back only through lerobot's LeRobotDataset."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from processes import descendants, running

from ldt.cli.main import main
from ldt.env.factory import draw_seeds
from ldt.data.contracts import COLLECT_FEATURES, STATE_KEY
from ldt.env.factory import TELEMETRY_NAMES, ObsTransform, car_telemetry

REPO_ROOT = Path(__file__).resolve().parents[1]


def load(root: Path) -> LeRobotDataset:
    return LeRobotDataset("local/test", root=root)


def columns(ds: LeRobotDataset) -> dict[str, np.ndarray]:
    hf = ds.hf_dataset.with_format("numpy")
    return {k: np.asarray(hf[k]) for k in ["episode_index", "frame_index", "action", "next.reward",
                                          "next.done", "next.truncated", "return_to_go", "seed",
                                          "policy_index", STATE_KEY]}


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return 10 * np.log10(255.0**2 / max(mse, 1e-12))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("collect") / "raw"
    rc = main(["collect", "--behaviour", "random", "--behaviour", "pursuit:skill=1", "--episodes", "4",
               "--max-steps", "40", "--seed", "3", "--workers", "2", "--out", str(out)])
    assert rc == 0
    return out


@pytest.mark.slow
def test_features_dtypes_and_shapes(mixed):
    ds = load(mixed)
    assert ds.meta.total_episodes == 4 and ds.meta.total_frames == 160
    assert ds.fps == 50
    for key, spec in COLLECT_FEATURES.items():
        assert ds.features[key]["dtype"] == spec["dtype"], key
        assert tuple(ds.features[key]["shape"]) == spec["shape"], key
    assert ds.features["action"]["names"] == ["steer", "gas", "brake"]
    info = json.loads((mixed / "meta" / "info.json").read_text())
    assert info["features"][STATE_KEY]["names"] == TELEMETRY_NAMES and len(TELEMETRY_NAMES) == 7
    item = ds[0]
    assert tuple(item["observation.image"].shape) == (3, 96, 96)
    # every episode's video holds every frame (the last frame of each decodes)
    ends = np.flatnonzero(np.asarray(ds.hf_dataset.with_format("numpy")["next.done"]).reshape(-1))
    for row in ends:
        assert tuple(ds[int(row)]["observation.image"].shape) == (3, 96, 96)
    cols = columns(ds)
    assert cols["action"].dtype == np.float32 and cols["return_to_go"].dtype == np.float32
    assert cols["seed"].dtype == np.int64 and cols["policy_index"].dtype == np.int64


def test_return_to_go_done_truncated_and_plan(mixed):
    cols = columns(load(mixed))
    seeds = draw_seeds(3, 4)
    got = {}
    for ep in np.unique(cols["episode_index"]):
        m = cols["episode_index"] == ep
        r = cols["next.reward"][m].reshape(-1).astype(np.float64)
        rtg = cols["return_to_go"][m].reshape(-1)
        np.testing.assert_allclose(rtg, np.cumsum(r[::-1])[::-1], rtol=1e-5, atol=1e-3)
        done = cols["next.done"][m].reshape(-1)
        assert done[-1] and not done[:-1].any()
        trunc = cols["next.truncated"][m].reshape(-1)
        assert trunc[-1] and not trunc[:-1].any()  # cut by --max-steps 40
        assert np.array_equal(cols["frame_index"][m], np.arange(m.sum()))
        seed = int(cols["seed"][m][0])
        assert (cols["seed"][m] == seed).all()
        got[seed] = int(cols["policy_index"][m][0])
    # every planned episode once, policy i % 2 for episode i
    assert got == {s: i % 2 for i, s in enumerate(seeds)}


def test_replaying_actions_in_stock_gymnasium_gives_stored_rewards(mixed):
    cols = columns(load(mixed))
    env = gym.make("CarRacing-v3")  # gymnasium's own env, not ldt's fast one
    for ep in np.unique(cols["episode_index"]):
        m = cols["episode_index"] == ep
        env.reset(seed=int(cols["seed"][m][0]))
        replayed = [env.step(a)[1] for a in cols["action"][m]]
        np.testing.assert_array_equal(np.asarray(replayed, np.float32), cols["next.reward"][m].reshape(-1))


def test_state_is_the_stock_envs_car_telemetry_at_each_frame(mixed):
    cols = columns(load(mixed))
    assert cols[STATE_KEY].dtype == np.float32 and cols[STATE_KEY].shape == (160, 7)
    env = gym.make("CarRacing-v3")
    for ep in np.unique(cols["episode_index"]):
        m = cols["episode_index"] == ep
        env.reset(seed=int(cols["seed"][m][0]))
        replayed = []
        for a in cols["action"][m]:
            replayed.append(car_telemetry(env))
            env.step(a)
        np.testing.assert_array_equal(np.stack(replayed), cols[STATE_KEY][m])
    # a car that moves: speed and wheel speeds rise from 0, the policies steer
    state = cols[STATE_KEY]
    assert state[cols["frame_index"] == 0, 0].max() == 0.0 and state[:, 0].max() > 5.0
    assert np.abs(state[:, 5]).max() > 0.01 and np.abs(state[:, 1:5]).max() > 10.0


def test_skipping_lerobots_noop_image_embedding_writes_the_same_parquet(tmp_path):
    import pyarrow.parquet as pq

    from ldt.collect.recording import run_episode, write_episode_dataset
    from ldt.env.factory import make_env
    from ldt.policies import make_policy

    episode = run_episode(make_env(max_episode_steps=12), make_policy("pursuit:skill=0.5"), 3)
    for fast in (False, True):
        write_episode_dataset(tmp_path / str(fast), episode, 3, 1, fast_write=fast)
    tables = [pq.read_table(next((tmp_path / str(f) / "data").glob("*/*.parquet"))) for f in (False, True)]
    assert tables[0].num_rows == 12 and tables[0].equals(tables[1])
    # the schema's features are the same; only the `datasets` fingerprint of the skipped map differs
    hf = [json.loads(t.schema.metadata[b"huggingface"]) for t in tables]
    assert hf[0].pop("fingerprint") and "fingerprint" not in hf[1] and hf[0] == hf[1]
    for name in ("meta/info.json", "meta/stats.json"):
        assert (tmp_path / "False" / name).read_text() == (tmp_path / "True" / name).read_text()


def test_frames_match_the_env_within_measured_psnr(mixed):
    ds = load(mixed)
    cols = columns(ds)
    env = gym.make("CarRacing-v3")
    tf = ObsTransform()
    m = np.flatnonzero(cols["episode_index"] == 1)
    obs, _ = env.reset(seed=int(cols["seed"][m[0]]))
    rgb, gray = [], []
    for row in m:
        stored = (ds[int(row)]["observation.image"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        rgb.append(psnr(obs, stored))
        gray.append(psnr(tf(obs), tf(stored)))
        obs, *_ = env.step(cols["action"][row])
    # README: H.264 4:4:4 crf 10 measured ~43.7 dB RGB / ~48.9 dB at the 64x64 gray input
    assert np.median(rgb) > 38.0
    assert np.median(gray) > 40.0


def test_card_and_metadata(mixed):
    meta = json.loads((mixed / "meta" / "ldt.json").read_text())
    assert [p["spec"] for p in meta["policies"]] == ["random", "pursuit:skill=1"]
    assert meta["policies"][1]["params"] == {"skill": 1.0}
    assert meta["env_id"] == "CarRacing-v3" and meta["gymnasium_version"] == gym.__version__
    card = (mixed / "README.md").read_text()
    assert card.startswith("---\n") and "- LeRobot" in card and "license: apache-2.0" in card
    cols = columns(load(mixed))
    for p in (0, 1):
        first = (cols["policy_index"] == p) & (cols["frame_index"] == 0)
        rets = cols["return_to_go"][first].reshape(-1).astype(np.float64)
        spec = meta["policies"][p]["spec"]
        row = f"| {p} | `{spec}` | 2 | 80 | {rets.mean():.1f} ± {rets.std():.1f} |"
        assert row in card, (row, card)


@pytest.mark.slow
def test_kill_9_mid_episode_then_resume(tmp_path):
    out = tmp_path / "raw"
    cmd = [sys.executable, "-m", "ldt", "collect", "--behaviour", "pursuit:skill=0.5", "--episodes", "4",
           "--max-steps", "150", "--seed", "11", "--publish-every", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    info = out / "meta" / "info.json"
    deadline = time.time() + 300
    while time.time() < deadline:  # wait for the first published episode, then kill during the next
        if info.exists() and json.loads(info.read_text())["total_episodes"] >= 1:
            break
        time.sleep(0.2)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    ds = load(out)
    n = ds.meta.total_episodes
    assert 1 <= n < 4
    cols = columns(ds)
    for ep in range(n):  # whole episodes only: each ends on a done frame
        m = cols["episode_index"] == ep
        assert cols["next.done"][m].reshape(-1)[-1]
    rc = main(["collect", "--episodes", "4", "--max-steps", "150", "--seed", "11", "--out", str(out), "--resume"])
    assert rc == 0
    cols = columns(load(out))
    first = cols["frame_index"] == 0
    assert sorted(cols["seed"][first].tolist()) == sorted(draw_seeds(11, 4))  # none lost, none repeated
    assert not (out.parent / "raw.parts").exists()


def test_kill_9_of_the_leader_alone_ends_its_pool_workers(tmp_path):
    """kill -9 of an in-process `collect --workers 2`'s own pid (not its group): its spawned workers, which never
    run the at-fork watch, went on writing episodes into its folder for half an hour. They now die with it."""
    out = tmp_path / "raw"
    cmd = [sys.executable, "-m", "ldt", "collect", "--behaviour", "pursuit:skill=0.5", "--episodes", "6",
           "--max-steps", "400", "--seed", "11", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(descendants(proc.pid)) < 2:  # the two workers (and a resource tracker)
        time.sleep(0.2)
    time.sleep(3.0)  # both rolling out an episode
    workers = descendants(proc.pid)
    assert len(workers) >= 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.time()
    while time.time() - t0 < 5 and any(running(p) for p in workers):
        time.sleep(0.1)
    left = [p for p in workers if running(p)]
    if left:
        os.killpg(proc.pid, signal.SIGKILL)
    assert not left, "a pool worker outlived its killed leader"


def _snapshot(root: Path) -> dict[str, float]:
    return {str(p): p.stat().st_mtime for p in root.rglob("*")}


def test_refusals_touch_nothing(mixed, tmp_path, capsys):
    before = _snapshot(mixed)
    assert main(["collect", "--behaviour", "pursuit:skill=1", "--episodes", "1", "--out", str(mixed)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["collect", "--behaviour", "ppo-best", "--episodes", "1", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown policy spec 'ppo-best'" in err and "pursuit:skill=S" in err and len(err.strip().splitlines()) == 1
    for flag in ("--episodes", "--workers", "--max-steps"):
        argv = ["collect", "--behaviour", "random", "--episodes", "1", "--out", str(tmp_path / "y"), flag, "0"]
        assert main(argv) == 2
        assert f"argument {flag}: must be >= 1, got 0" in capsys.readouterr().err  # refused at parse time
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    # resume with other policies than the dataset was collected with
    assert main(["collect", "--behaviour", "random", "--episodes", "5", "--max-steps", "40", "--seed", "3",
                 "--out", str(mixed), "--resume"]) == 2
    assert "differs from the dataset's policies" in capsys.readouterr().err
    assert _snapshot(mixed) == before

    # a dataset written with other features
    other = tmp_path / "other"
    ds = LeRobotDataset.create("local/other", fps=50, root=other, use_videos=False,
                               features={"action": {"dtype": "float32", "shape": (2,), "names": None}})
    ds.add_frame({"action": np.zeros(2, np.float32), "task": "t"})
    ds.save_episode()
    ds.finalize()
    before = _snapshot(other)
    assert main(["collect", "--behaviour", "random", "--episodes", "2", "--out", str(other), "--resume"]) == 2
    assert "was not made by ldt" in capsys.readouterr().err  # refused by ownership (ldt.core.runs), before its features
    assert _snapshot(other) == before
