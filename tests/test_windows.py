"""The window loader: contents at episode boundaries, sampling in proportion to length, filters, refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from latent_data import write_latent_dataset
from torch.utils.data import DataLoader

from ldt.cli.main import main
from ldt.data.contracts import ContractError
from ldt.data.windows import LatentEpisodes, WindowDataset


@pytest.fixture(scope="module")
def hand_made(tmp_path_factory):
    # episode 0: 5 frames (policy 0), episode 1: 3 frames (policy 1), episode 2: 4 frames (policy 0)
    return write_latent_dataset(tmp_path_factory.mktemp("w") / "lat", [5, 3, 4], dim=4, hand_made=True)


def test_windows_at_episode_boundaries_match_hand_computed_values(hand_made):
    ep = LatentEpisodes.load(str(hand_made))
    assert ep.num_episodes == 3 and ep.num_frames == 12 and ep.latent_dim == 4
    # rows: ep0 = 0..4, ep1 = 5..7, ep2 = 8..11; windows of K=4 ending at these rows
    b = ep.windows(np.array([0, 4, 5, 7, 9]), context=4)
    assert b["states"].shape == (5, 4, 4) and b["actions"].shape == (5, 4, 3)
    assert b["returns_to_go"].shape == (5, 4, 1) and b["timesteps"].shape == (5, 4)
    np.testing.assert_array_equal(b["mask"], [
        [0, 0, 0, 1],   # first frame of ep0: three left pads
        [1, 1, 1, 1],   # ep0 t=1..4: no pad
        [0, 0, 0, 1],   # first frame of ep1: never reaches back into ep0
        [0, 1, 1, 1],   # ep1 t=0..2
        [0, 0, 1, 1],   # ep2 t=0..1
    ])
    np.testing.assert_array_equal(b["states"][..., 0], [
        [0, 0, 0, 0], [1, 2, 3, 4], [0, 0, 0, 100], [0, 100, 101, 102], [0, 0, 200, 201]])
    assert np.all(b["states"] == b["states"][..., :1])  # every latent dimension carries the same value
    # the return_to_go column (50 + 100 e - t), not a recomputed sum of rewards (e + t)
    np.testing.assert_array_equal(b["returns_to_go"][..., 0], [
        [0, 0, 0, 50], [49, 48, 47, 46], [0, 0, 0, 150], [0, 150, 149, 148], [0, 0, 250, 249]])
    np.testing.assert_array_equal(b["timesteps"], [
        [0, 0, 0, 0], [1, 2, 3, 4], [0, 0, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]])
    np.testing.assert_allclose(b["actions"][..., 0], np.array([
        [0, 0, 0, 0], [1, 2, 3, 4], [0, 0, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]]) / 1000.0)
    np.testing.assert_array_equal(b["actions"][..., 1], 0.5 * b["mask"])  # pads are zero actions
    assert b["states"].dtype == np.float32 and b["timesteps"].dtype == np.int64 and b["mask"].dtype == bool
    # episode facts the trainer records
    np.testing.assert_array_equal(ep.episode_returns(), [50, 150, 250])
    assert ep.env_seeds() == [1000, 1001, 1002]


def test_window_longer_than_the_episode_is_all_padding_before_it(hand_made):
    b = LatentEpisodes.load(str(hand_made)).windows(np.array([7]), context=6)
    np.testing.assert_array_equal(b["mask"][0], [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(b["states"][0, :, 0], [0, 0, 0, 100, 101, 102])


def test_policy_filter_keeps_only_that_policys_episodes(hand_made):
    ep = LatentEpisodes.load(str(hand_made), policies=[1])
    assert ep.num_episodes == 1 and ep.num_frames == 3
    assert set(np.unique(ep.policy_index)) == {1}
    assert ep.all_seeds == [1000, 1001, 1002]  # seeds of the whole dataset survive the filter
    b = ep.windows(np.array([0, 2]), context=3)
    np.testing.assert_array_equal(b["states"][..., 0], [[0, 0, 100], [100, 101, 102]])
    with pytest.raises(ContractError, match=r"no episodes of policy index \[7\]"):
        LatentEpisodes.load(str(hand_made), policies=[7])


def test_sampling_is_proportional_to_episode_length(tmp_path):
    root = write_latent_dataset(tmp_path / "lat", [100, 300], dim=4)
    ep = LatentEpisodes.load(str(root))
    ends = ep.sample_ends(np.random.default_rng(0), 40_000)
    frac_long = np.mean(ep.episode_index[ends] == 1)
    assert abs(frac_long - 0.75) < 0.01
    # every end frame is equally likely: within-episode positions are uniform too
    counts = np.bincount(ends, minlength=ep.num_frames)
    assert counts.min() > 40_000 / 400 * 0.5 and counts.max() < 40_000 / 400 * 1.6


def test_window_stream_feeds_a_dataloader_reproducibly(hand_made):
    ep = LatentEpisodes.load(str(hand_made))
    a = list(DataLoader(WindowDataset(ep, context=4, batch_size=8, seed=3, num_batches=2), batch_size=None))
    b = list(DataLoader(WindowDataset(ep, context=4, batch_size=8, seed=3, num_batches=2), batch_size=None))
    c = list(DataLoader(WindowDataset(ep, context=4, batch_size=8, seed=3, rank=1, num_batches=2), batch_size=None))
    assert len(a) == 2 and a[0]["states"].shape == (8, 4, 4) and a[0]["mask"].dtype == torch.bool
    assert all(torch.equal(x[k], y[k]) for x, y in zip(a, b) for k in x)
    assert not torch.equal(a[0]["states"], c[0]["states"])  # each rank draws its own windows
    # every window is consistent: its last step is real, timesteps rise by one over real steps
    for batch in a:
        assert batch["mask"][:, -1].all()
        t = batch["timesteps"].numpy()
        m = batch["mask"].numpy()
        assert np.all(np.diff(t, axis=1)[m[:, 1:] & m[:, :-1]] == 1)


def test_raw_dataset_is_refused_by_loader_and_trainer(tmp_path, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from ldt.data.contracts import RAW_FEATURES, TASK, base_meta, write_ldt_meta

    root = tmp_path / "raw"
    ds = LeRobotDataset.create("local/raw", fps=50, features=RAW_FEATURES, root=root, use_videos=True)
    for t in range(3):
        ds.add_frame({"observation.image": np.zeros((96, 96, 3), np.uint8), "action": np.zeros(3, np.float32),
                      "next.reward": np.zeros(1, np.float32), "next.done": np.array([t == 2]),
                      "next.truncated": np.array([False]), "return_to_go": np.zeros(1, np.float32),
                      "seed": np.array([1], np.int64), "policy_index": np.array([0], np.int64), "task": TASK})
    ds.save_episode()
    ds.finalize()
    write_ldt_meta(root, {**base_meta("raw"), "policies": [{"index": 0, "spec": "random"}]})
    with pytest.raises(ContractError, match="not a latent dataset"):
        LatentEpisodes.load(str(root))
    capsys.readouterr()  # drop lerobot's progress output from writing the dataset
    assert main(["train", "dt", "--dataset", str(root), "--out", str(tmp_path / "ck")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ldt train: error:") and "not a latent dataset" in err and err.count("\n") == 1
    assert not (tmp_path / "ck" / "config.json").exists()
    assert main(["train", "dt", "--dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "ck2")]) == 2
