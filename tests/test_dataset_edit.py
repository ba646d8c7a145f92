"""`ldt merge` / `ldt split`, and what lerobot's own editing tools do to ldt's metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from ldt.cli.main import main
from ldt.data.contracts import LDT_META, check_ldt_dataset, read_columns, read_ldt_meta

COLS = ["episode_index", "frame_index", "seed", "policy_index", "next.reward", "return_to_go", "action"]


def collect(out: Path, policies: list[str], episodes: int, seed: int) -> Path:
    argv = ["collect", "--episodes", str(episodes), "--max-steps", "20", "--seed", str(seed), "--out", str(out)]
    for p in policies:
        argv += ["--behaviour", p]
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("edit")
    return {
        # two collections whose policy tables disagree: index 0 is `random` in one, `pursuit:skill=1` in the other
        "a": collect(root / "a", ["random", "pursuit:skill=1"], 3, seed=0),
        "b": collect(root / "b", ["pursuit:skill=1", "pursuit:skill=0.3"], 2, seed=1),
        "same_seed": collect(root / "c", ["pursuit:skill=0.3"], 2, seed=0),  # the default --seed again
    }


def per_episode(root: Path) -> dict[int, dict]:
    """seed -> the episode's spec, rewards, return_to_go and actions, via the dataset's own policy table."""
    cols = read_columns(root, COLS)
    specs = [p["spec"] for p in read_ldt_meta(root)["policies"]]
    out = {}
    for ep in np.unique(cols["episode_index"]):
        m = cols["episode_index"] == ep
        out[int(cols["seed"][m][0])] = {"spec": specs[int(cols["policy_index"][m][0])],
                                        "rewards": cols["next.reward"][m], "rtg": cols["return_to_go"][m],
                                        "action": cols["action"][m]}
    return out


@pytest.mark.slow
def test_merge_remaps_policy_index_into_one_table(runs, tmp_path):
    out = tmp_path / "merged"
    assert main(["merge", str(runs["a"]), str(runs["b"]), "--out", str(out)]) == 0
    meta = check_ldt_dataset(out, "raw")
    assert [p["spec"] for p in meta["policies"]] == ["random", "pursuit:skill=1", "pursuit:skill=0.3"]
    assert [p["index"] for p in meta["policies"]] == [0, 1, 2]
    assert [s["policy_index_map"] for s in meta["merged_from"]] == [[0, 1], [1, 2]]
    assert "reused_seeds" not in meta
    # every episode keeps its own policy (by spec), rewards, actions and return_to_go
    want = {**per_episode(runs["a"]), **per_episode(runs["b"])}
    got = per_episode(out)
    assert sorted(got) == sorted(want) and len(got) == 5
    for seed, ep in got.items():
        assert ep["spec"] == want[seed]["spec"], seed
        for key in ("rewards", "rtg", "action"):
            assert np.array_equal(ep[key], want[seed][key]), (seed, key)
        r = ep["rewards"].astype(np.float64)
        np.testing.assert_allclose(ep["rtg"], np.cumsum(r[::-1])[::-1], rtol=1e-5, atol=1e-4)
    # lerobot reads it whole: frames decode, stats follow the new indices
    ds = LeRobotDataset("local/merged", root=out)
    assert ds.meta.total_episodes == 5 and ds.meta.total_frames == 100
    pol = ds.meta.stats["policy_index"]
    assert float(pol["min"][0]) == 0 and float(pol["max"][0]) == 2
    assert tuple(ds[99]["observation.image"].shape) == (3, 96, 96)
    import pyarrow.parquet as pq

    eps = pq.read_table(next((out / "meta" / "episodes").glob("*/*.parquet"))).to_pydict()
    assert eps["stats/policy_index/max"] == [[0.0], [1.0], [0.0], [1.0], [2.0]] == eps["stats/policy_index/min"]
    card = (out / "README.md").read_text()
    assert "| 1 | `pursuit:skill=1` | 2 | 40 |" in card and "| 2 | `pursuit:skill=0.3` | 1 | 20 |" in card


def test_merge_refuses_reused_seeds_and_reports_them_when_allowed(runs, tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["merge", str(runs["a"]), str(runs["same_seed"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ldt merge: error: 2 env seeds are used by episodes of more than one dataset")
    assert "--allow-reused-seeds" in err and err.count("\n") == 1
    assert not out.exists() and not list(tmp_path.glob(".m.*"))
    assert main(["merge", str(runs["a"]), str(runs["same_seed"]), "--out", str(out), "--allow-reused-seeds"]) == 0
    assert "2 env seeds are used by more than one episode" in capsys.readouterr().out
    meta = check_ldt_dataset(out, "raw")
    cols = read_columns(out, ["frame_index", "seed"])
    seeds = cols["seed"][cols["frame_index"] == 0]
    assert meta["reused_seeds"] == sorted(int(s) for s in np.unique(seeds) if (seeds == s).sum() > 1)
    assert len(meta["reused_seeds"]) == 2


def test_split_keeps_metadata_and_card(runs, tmp_path):
    out = tmp_path / "parts"
    assert main(["split", str(runs["b"]), "--out", str(out), "--split", "train=0", "--split", "val=1"]) == 0
    src = read_ldt_meta(runs["b"])
    want = per_episode(runs["b"])
    for name, ep in (("train", 0), ("val", 1)):
        meta = check_ldt_dataset(out / name, "raw")
        assert meta["policies"] == src["policies"] and meta["split"]["episodes"] == [ep]
        assert meta["split"]["name"] == name and meta["repo_id"] == f"local/parts-{name}"
        got = per_episode(out / name)
        assert len(got) == 1
        seed, e = next(iter(got.items()))
        assert e["spec"] == want[seed]["spec"] and np.array_equal(e["rtg"], want[seed]["rtg"])
        card = (out / name / "README.md").read_text()
        assert card.startswith("---\n") and f"| {ep} | `{src['policies'][ep]['spec']}` | 1 | 20 |" in card
    assert main(["split", str(runs["b"]), "--out", str(tmp_path / "bad"), "--split", "x=0-5"]) == 2
    assert not (tmp_path / "bad").exists()


def test_lerobot_tools_drop_ldt_metadata_and_every_verb_refuses_alike(runs, tmp_path, capsys):
    from lerobot.datasets import dataset_tools

    parts = dataset_tools.split_dataset(LeRobotDataset("local/a", root=runs["a"]), {"x": [0, 1]},
                                        output_dir=tmp_path / "lr")
    root = Path(parts["x"].root)
    assert (root / "meta" / "info.json").exists()
    assert not (root / LDT_META).exists() and not (root / "README.md").exists()  # what lerobot's tools do
    capsys.readouterr()
    verbs = [["encode", "--dataset", str(root), "--vae", str(tmp_path / "no-vae"), "--out", str(tmp_path / "l")],
             ["split", str(root), "--out", str(tmp_path / "s"), "--split", "a=0"],
             ["merge", str(root), str(runs["b"]), "--out", str(tmp_path / "m")]]
    reasons = set()
    for argv in verbs:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"ldt {argv[0]}: error: ") and "\n" not in err, err
        reasons.add(err.split(": error: ", 1)[1])
    # one check (contracts.check_ldt_dataset) behind every verb: the same reason, after where it looked
    assert all(str(root) in r for r in reasons)
    assert {r.split(": ", 1)[1] for r in reasons} == {
        f"no {LDT_META} (ldt's policy table and provenance): not written by ldt (`ldt import` takes any "
        "LeRobotDataset), or edited by a lerobot tool that drops it (use `ldt merge` / `ldt split`)"}
    # collect --resume refuses it earlier: a folder ldt did not make is never written into (ldt.core.runs)
    assert main(["collect", "--episodes", "2", "--max-steps", "20", "--out", str(root), "--resume"]) == 2
    assert "not made by ldt" in capsys.readouterr().err
    for name in ("l", "s", "m"):  # train-vae reads frames only: it takes this folder (tests/test_import.py)
        assert not (tmp_path / name).exists()
    assert json.loads((root / "meta" / "info.json").read_text())["total_episodes"] == 2
