"""Issue 36: a LeRobotDataset made with LeRobot's own API (two cameras `observation.images.*`, its own
`observation.state`, no `next.truncated`, no ldt columns, 10 fps) imported with `ldt import`, then trained through
train-vae, encode, train dt and eval; and every missing requirement named in one refusal."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from ldt.cli.main import main
from ldt.collect.recording import run_episode
from ldt.data.contracts import LDT_META, read_columns, sha256_file
from ldt.data.importing import plan_import
from ldt.env.factory import make_env
from ldt.policies import make_policy

FPS = 10
FRONT, TOP = "observation.images.front", "observation.images.top"


def _lerobot_dataset(root: Path, episodes: int = 3, steps: int = 30) -> dict[int, np.ndarray]:
    """Real CarRacing episodes written the way a LeRobot user writes theirs; returns each episode's rewards."""
    features = {
        FRONT: {"dtype": "video", "shape": (96, 96, 3), "names": ["height", "width", "channels"]},
        TOP: {"dtype": "video", "shape": (48, 64, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (4,), "names": None},
        "action": {"dtype": "float32", "shape": (3,), "names": ["steer", "gas", "brake"]},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id="someone/carracing", fps=FPS, features=features, root=root,
                               robot_type="car", use_videos=True)
    env, rewards = make_env(max_episode_steps=steps), {}
    policy = make_policy("pursuit:skill=0.8")
    for ep in range(episodes):
        episode = run_episode(env, policy, seed=500 + ep)
        for t, frame in enumerate(episode["observation.image"]):
            ds.add_frame({FRONT: frame, TOP: cv2.resize(frame, (64, 48), interpolation=cv2.INTER_AREA),
                          "observation.state": episode["observation.state"][t][:4],
                          "action": episode["action"][t], "next.reward": episode["next.reward"][t],
                          "next.done": episode["next.done"][t], "task": "drive"})
        ds.save_episode()
        rewards[ep] = episode["next.reward"][:, 0].astype(np.float64)
    ds.finalize()
    env.close()
    return rewards


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("byo") / "someone-carracing"
    return root, _lerobot_dataset(root)


@pytest.mark.slow
def test_import_then_the_whole_chain(source, tmp_path, capsys):
    src, rewards = source
    raw = tmp_path / "raw"
    # two cameras: ldt will not guess which one to learn from
    assert main(["import", str(src), "--out", str(raw)]) == 2
    err = capsys.readouterr().err
    assert f"2 cameras ({FRONT}, {TOP}): choose one with --image-key" in err and not raw.exists()

    assert main(["import", str(src), "--out", str(raw), "--image-key", FRONT]) == 0
    said = capsys.readouterr().out
    assert "imported 3 episodes, 90 frames at 10 fps" in said and str(raw) in said
    meta = json.loads((raw / LDT_META).read_text())
    assert meta["image_key"] == FRONT and meta["fps"] == FPS and meta["policies"][0]["index"] == 0
    assert set(meta["imported"]["filled"]) == {"return_to_go", "next.truncated", "seed", "policy_index"}
    assert meta["imported"]["source"]["local"] is True and len(meta["imported"]["source"]["content_hash"]) == 64

    # lerobot's own reader takes it; return-to-go is the reversed cumulative sum of each episode's rewards
    ds = LeRobotDataset("local/raw", root=raw)
    assert ds.meta.total_episodes == 3 and ds.fps == FPS and set(ds.meta.video_keys) == {FRONT, TOP}
    cols = read_columns(raw, ["episode_index", "return_to_go", "next.truncated", "seed", "policy_index"])
    for ep, r in rewards.items():
        np.testing.assert_allclose(cols["return_to_go"][cols["episode_index"] == ep], np.cumsum(r[::-1])[::-1],
                                   rtol=1e-5, atol=1e-4)
    assert not cols["next.truncated"].any() and set(cols["seed"]) == {-1} and set(cols["policy_index"]) == {0}
    # the videos are the source's own files, not re-encoded
    for video in src.glob("videos/*/*/*.mp4"):
        assert sha256_file(raw / video.relative_to(src)) == sha256_file(video)
    frame = ds[0]
    assert tuple(frame[FRONT].shape) == (3, 96, 96) and tuple(frame[TOP].shape) == (3, 48, 64)
    assert "ldt import" in (raw / "README.md").read_text()

    vae, latent, dt = tmp_path / "vae", tmp_path / "latent", tmp_path / "dt"
    for argv in (["train-vae", "--dataset", str(raw), "--out", str(vae), "--preset", "tiny", "--steps", "4"],
                 ["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(latent)],
                 ["train", "dt", "--dataset", str(latent), "--out", str(dt), "--preset", "tiny", "--steps", "6"],
                 ["eval", "--policy", str(dt), "--episodes", "1", "--max-steps", "20", "--out", str(tmp_path / "e.json")]):
        assert main(argv) == 0, argv
    assert json.loads((vae / "config.json").read_text())["dataset"]["image_key"] == FRONT
    lat = LeRobotDataset("local/latent", root=latent)
    assert lat.meta.video_keys == [] and lat.meta.total_frames == 90 and lat.fps == FPS
    assert json.loads((latent / LDT_META).read_text())["imported"]["image_key"] == FRONT
    result = json.loads((tmp_path / "e.json").read_text())
    assert len(result["returns"]) == 1 and np.isfinite(result["returns"][0])


def test_train_vae_reads_any_lerobot_dataset_by_its_camera(source, tmp_path, capsys):
    """train-vae needs frames only: the LeRobot-made folder as it is, no import, with --image-key."""
    src, _ = source
    vae = tmp_path / "vae"
    assert main(["train-vae", "--dataset", str(src), "--out", str(vae), "--preset", "tiny", "--steps", "2"]) == 2
    assert "missing feature 'observation.image'" in capsys.readouterr().err  # names its cameras and the flag
    assert not (vae / "config.json").exists()
    assert main(["train-vae", "--dataset", str(src), "--out", str(tmp_path / "vae2"), "--preset", "tiny",
                 "--steps", "2", "--image-key", TOP]) == 0
    assert json.loads((tmp_path / "vae2" / "config.json").read_text())["dataset"]["image_key"] == TOP


def test_every_missing_requirement_in_one_refusal():
    info = {"codebase_version": "v2.1", "fps": 10, "features": {
        "observation.images.cam": {"dtype": "image", "shape": (64, 64, 3)},
        "action": {"dtype": "float64", "shape": (7,)},
        "seed": {"dtype": "float32", "shape": (1,)}}}
    _, problems = plan_import(info, None, "next.reward", None, "episode_policy")
    text = "; ".join(problems)
    for part in ("codebase_version v2.1", "stored as image, not video", "the source's 'action' is float64 (7,), but ldt's is float32 (3,) (steer, gas, brake)",
                 "no reward feature 'next.reward'", "no scalar feature 'episode_policy' for --policy-key",
                 "the source's 'seed' is float32 (1,), but ldt's is int64 (1,)"):
        assert part in text, (part, text)
    assert len(problems) == 6


def test_a_refused_import_writes_nothing(source, tmp_path, capsys):
    src, _ = source
    out = tmp_path / "raw"
    assert main(["import", str(src), "--out", str(out), "--image-key", FRONT, "--reward-key", "reward"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no reward feature 'reward'" in err and "\n" not in err
    assert not out.exists() and not list(tmp_path.glob(".raw*"))
