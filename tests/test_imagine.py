"""Issue 38 (imagination as data): `ldt imagine` writes tagged dreams that beat the real continuation, only real
data goes where real data is required, and `ldt train --imagined` mixes the dreamt frames in at the asked share."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_world_model import linear_world, train_tiny_world_model

from clirun import cli
from ldt.cli.main import main
from ldt.data.contracts import read_columns


@pytest.fixture(scope="module")
def dreams(tmp_path_factory):
    base = tmp_path_factory.mktemp("imagine")
    data = linear_world(base / "lat")
    wm, bc = train_tiny_world_model(data, base / "wm", 400), base / "bc"
    assert main(["train", "bc", "--dataset", str(data), "--out", str(bc), "--preset", "tiny", "--steps", "20"]) == 0
    return base, data, wm, bc


def _episodes(root):
    cols = read_columns(root, ["episode_index", "seed", "next.reward", "return_to_go", "imagined", "uncertainty",
                               "next.done", "next.truncated"])
    return cols, [np.flatnonzero(cols["episode_index"] == e) for e in np.unique(cols["episode_index"])]


def test_kept_dreams_are_tagged_and_promise_more_than_what_really_happened(dreams, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    base, data, wm, bc = dreams
    out = base / "imagined"
    assert main(["imagine", "--world-model", str(wm), "--policy", str(bc), "--segments", "24", "--horizon", "30",
                 "--noise", "0.1", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    meta = json.loads((out / "meta" / "ldt.json").read_text())
    record = meta["imagined"]
    assert record["tried"] == 24 and 0 < record["kept"] <= 24 and f"kept {record['kept']} of 24 dreams" in said
    assert record["filter"] and record["world_model"]["repo_id"] == str(wm) and meta["encoder"]["hash"] == "f" * 64
    card = (out / "README.md").read_text()
    assert "imagined data (not real episodes)" in card and "were dreamt by a world model" in card
    assert f"| dreams tried / kept | 24 / {record['kept']} |" in card and "- imagined" in card
    ds = LeRobotDataset("local/imagined", root=out)  # lerobot's own reader
    assert ds.meta.total_episodes == record["kept"] and "imagined" in ds.features and "uncertainty" in ds.features
    real_cols = read_columns(data, ["seed", "next.reward", "frame_index"])
    r_scale = float(np.std(real_cols["next.reward"]))
    cols, eps = _episodes(out)
    for rows in eps:
        tag = cols["imagined"][rows].reshape(-1).astype(bool)
        n_real = int((~tag).sum())
        assert n_real >= 4 and not tag[:n_real].any() and tag[n_real:].all()  # a real prefix, then the dream
        u = cols["uncertainty"][rows].reshape(-1)
        assert (u[:n_real] == 0).all() and (u[n_real:] > 0).all()
        r = cols["next.reward"][rows].reshape(-1).astype(np.float64)
        np.testing.assert_allclose(cols["return_to_go"][rows].reshape(-1), np.cumsum(r[::-1])[::-1], rtol=1e-5)
        # the source episode's real rewards agree on the prefix; its real continuation earned less than the dream
        src = real_cols["seed"] == cols["seed"][rows][0]
        real_r = real_cols["next.reward"][src].reshape(-1)
        np.testing.assert_allclose(r[:n_real], real_r[:n_real], rtol=1e-6)
        span = min(len(rows), len(real_r)) - n_real  # the steps both the dream and the real episode ran
        dreamt = r[n_real:n_real + span].sum() - 1.0 * r_scale * u[n_real:n_real + span].sum()
        assert dreamt > real_r[n_real:n_real + span].sum() - 1e-4


def test_dreams_start_only_in_the_best_episodes_with_top_percent(dreams):
    base, data, wm, bc = dreams
    out = base / "imagined-top"
    assert main(["imagine", "--world-model", str(wm), "--policy", str(bc), "--segments", "12", "--horizon", "10",
                 "--keep-all", "--top-percent", "25", "--out", str(out)]) == 0
    hold = set(json.loads((wm / "config.json").read_text())["holdout_episodes"])
    real = read_columns(data, ["seed", "episode_index", "return_to_go", "frame_index"])
    first = real["frame_index"] == 0
    returns = {int(s): float(g) for s, g, e in zip(real["seed"][first], real["return_to_go"][first],
                                                   real["episode_index"][first]) if int(e) not in hold}
    best = sorted(returns, key=returns.get, reverse=True)[:int(np.ceil(0.25 * len(returns)))]
    cols, eps = _episodes(out)
    started_in = {int(cols["seed"][rows][0]) for rows in eps}
    assert len(eps) == 12 and started_in <= set(best) and len(started_in) > 1, (started_in, best)
    record = json.loads((out / "meta" / "ldt.json").read_text())["imagined"]
    assert record["top_percent"] == 25 and record["start_episodes"] == len(best)


def test_the_ablations_keep_every_dream_and_dream_on_past_the_uncertainty_stop(dreams):
    base, data, wm, bc = dreams
    out = base / "all"
    assert main(["imagine", "--world-model", str(wm), "--policy", str(bc), "--segments", "8", "--horizon", "12",
                 "--keep-all", "--no-uncertainty-stop", "--out", str(out)]) == 0
    meta = json.loads((out / "meta" / "ldt.json").read_text())["imagined"]
    assert meta["kept"] == meta["tried"] == 8 and not meta["filter"] and not meta["uncertainty_stop"]
    cols, eps = _episodes(out)
    for rows in eps:  # each dream ran its 12 steps unless the world model said the episode terminated
        dreamt = int(cols["imagined"][rows].sum())
        ended_by_term = not cols["next.truncated"][rows][-1]
        assert dreamt == 12 or (ended_by_term and dreamt < 12)


def test_imagined_data_is_refused_where_real_data_is_needed_and_mixed_in_at_the_asked_share(dreams, tmp_path,
                                                                                              capsys):
    from ldt.data.windows import LatentEpisodes

    base, data, wm, bc = dreams
    imagined = base / "all"
    if not imagined.exists():  # (run alone: the ablation test above made it otherwise)
        assert main(["imagine", "--world-model", str(wm), "--policy", str(bc), "--segments", "8", "--horizon", "12",
                     "--keep-all", "--out", str(imagined)]) == 0
    rc, err = cli(capsys, "train-world-model", "--dataset", imagined, "--out", tmp_path / "wm2", "--preset", "tiny")
    assert rc == 2 and "holds imagined data" in err and "a world model needs real episodes" in err
    rc, err = cli(capsys, "train", "bc", "--dataset", imagined, "--out", tmp_path / "x", "--preset", "tiny")
    assert rc == 2 and "holds imagined data" in err and "--imagined" in err
    rc, err = cli(capsys, "train", "iql", "--dataset", data, "--imagined", imagined, "--out", tmp_path / "y")
    assert rc == 2 and "iql trains with its own sampler" in err
    rc, err = cli(capsys, "train", "bc", "--dataset", data, "--imagined", imagined, "--imagined-fraction", "0.6",
                  "--out", tmp_path / "z")
    assert rc == 2 and "at most 0.5" in err

    mixed = LatentEpisodes.load(str(data)).with_imagined(LatentEpisodes.load(str(imagined)), 0.25)
    ends = mixed.sample_ends(np.random.default_rng(0), 64)
    assert mixed.imagined_rows[ends].sum() == 16  # exactly a quarter of the windows end on dreamt frames
    # the rest end on the real dataset's own frames, never on an imagined episode's copied real prefix
    real_data = LatentEpisodes.load(str(data))
    assert (ends[~mixed.imagined_rows[ends]] < real_data.num_frames).all()
    prefixes = np.flatnonzero(~mixed.imagined_rows[real_data.num_frames:]) + real_data.num_frames
    assert len(prefixes) and not np.isin(mixed.sample_ends(np.random.default_rng(1), 4096), prefixes).any()
    batch = mixed.windows(ends, 8)
    idx, mask = mixed.window_indices(ends, 8)
    on_dream = mixed.imagined_rows[ends]
    # a window ending on a dreamt frame learns its dreamt actions only; its real prefix is context
    assert (batch["loss_mask"][on_dream] == (mask & mixed.imagined_rows[idx])[on_dream]).all()
    assert (batch["loss_mask"][~on_dream] == mask[~on_dream]).all()
    assert (mask[on_dream] & ~mixed.imagined_rows[idx][on_dream]).any()  # some windows do reach into a prefix
    assert batch["loss_mask"][on_dream].sum() < mask[on_dream].sum()
    out = tmp_path / "bc-dream"
    assert main(["train", "bc", "--dataset", str(data), "--imagined", str(imagined), "--out", str(out),
                 "--preset", "tiny", "--steps", "6"]) == 0
    recorded = json.loads((out / "config.json").read_text())["dataset"]["imagined"]
    assert recorded == {"repo_id": str(imagined.resolve()), "revision": None, "local": True, "fraction": 0.25}
