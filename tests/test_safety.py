"""Issue 13: nothing lost, nothing silently wrong: owned --out folders, finite data, parse-time checks, atomic saves.

Every refusal is asserted three ways: the exit code, the one line naming the file / flag / column, and that every
file that existed before is byte-identical afterwards (`tree_hash` before and after).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from bad_inputs import copy_tree, edit_json, set_latent_value, tree_hash, truncate
from clirun import cli, start_hung
from latent_data import write_latent_dataset
from raw_data import write_raw_dataset
from safetensors.torch import load_file

from ldt.cli.main import main
from ldt.core.runs import MARKER, read_marker

REPO = Path(__file__).resolve().parent.parent
DT_TINY = ["--preset", "tiny", "--threads", "1"]


@pytest.fixture(scope="module")
def latent(tmp_path_factory) -> Path:
    return write_latent_dataset(tmp_path_factory.mktemp("lat") / "lat", [40, 30], dim=8)


@pytest.fixture(scope="module")
def ckpt(latent, tmp_path_factory) -> Path:
    """A tiny DT checkpoint (20 steps: one save, at the end)."""
    out = tmp_path_factory.mktemp("ck") / "dt"
    assert main(["train", "dt", "--dataset", str(latent), "--out", str(out), *DT_TINY, "--steps", "20"]) == 0
    return out


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    return write_raw_dataset(tmp_path_factory.mktemp("raw") / "raw", episodes=2, steps=12)


@pytest.fixture(scope="module")
def vae(raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("vae") / "vae"
    assert main(["train-vae", "--dataset", str(raw), "--out", str(out), "--preset", "tiny", "--steps", "4",
                 "--threads", "1"]) == 0
    return out


# ---------------------------------------------------------------- data loss (cases 1-4)


def test_1_train_policy_refuses_a_dt_checkpoint_folder(ckpt, capsys):
    before = tree_hash(ckpt)
    rc, err = cli(capsys, "train-policy", "ppo", "--out", ckpt, "--timesteps", "32")
    assert rc == 2
    assert f"--out {ckpt}" in err and "ldt train dt" in err and "train-policy" in err, err
    assert tree_hash(ckpt) == before


def test_1_probe_refuses_a_dt_checkpoint_folder_before_any_work(ckpt, latent, capsys):
    before = tree_hash(ckpt)
    rc, err = cli(capsys, "probe", "--dataset", latent, "--out", ckpt)
    assert rc == 2
    assert f"--out {ckpt}" in err and "ldt train dt" in err and "ldt probe" in err, err
    assert tree_hash(ckpt) == before


def test_2_collect_resume_with_fewer_episodes_is_refused_and_keeps_every_episode(tmp_path, capsys, monkeypatch):
    import ldt.collect.collection as collect

    out = tmp_path / "raw"
    argv = ["collect", "--behaviour", "random", "--max-steps", "8", "--seed", "5", "--out", out]
    real, calls = collect.collect_one, []

    def crash_on_third(task):  # episode 0 is published at once, episode 1 waits in OUT.parts, then a crash
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(collect, "collect_one", crash_on_third)
    with pytest.raises(KeyboardInterrupt):
        main([str(a) for a in [*argv, "--episodes", "4"]])
    monkeypatch.setattr(collect, "collect_one", real)
    parts = out.with_name("raw.parts")
    assert sorted(p.name for p in parts.glob("ep-*")) == ["ep-000001"]
    before = {"out": tree_hash(out), "parts": tree_hash(parts)}
    for fewer in ("1", "2", "3"):
        rc, err = cli(capsys, *argv, "--episodes", fewer, "--resume")
        assert rc == 2 and f"--episodes {fewer} is fewer than the 4" in err, err
        assert {"out": tree_hash(out), "parts": tree_hash(parts)} == before
    # the same plan resumes and loses nothing
    rc, _ = cli(capsys, *argv, "--episodes", "4", "--resume")
    assert rc == 0 and not parts.exists()
    from ldt.cards.datasets import episode_summary

    assert len(episode_summary(out)) == 4
    assert read_marker(out)["kind"] == "collect"
    # the same shrink of the published dataset: refused naming --episodes (not --seed, which did not change)
    before = tree_hash(out)
    rc, err = cli(capsys, *argv, "--episodes", "2", "--resume")
    assert rc == 2 and "--episodes 2 is fewer than the 4" in err, err
    assert tree_hash(out) == before


@pytest.mark.parametrize("which", ["its own training dataset", "a folder ldt did not make"])
def test_3_train_dt_refuses_an_out_it_did_not_make(latent, tmp_path, capsys, which):
    if which == "its own training dataset":
        out = latent
    else:
        out = tmp_path / "mine"
        out.mkdir()
        (out / "notes.txt").write_text("my notes\n")
    before = tree_hash(out)
    for extra in ([], ["--resume"]):
        rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", out, *DT_TINY, "--steps", "5", *extra)
        assert rc == 2 and f"--out {out}: already exists and was not made by ldt" in err, err
        assert tree_hash(out) == before


def test_3_a_verb_refuses_another_verbs_folder_naming_both(ckpt, vae, latent, capsys):
    before = tree_hash(vae)
    rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", vae, *DT_TINY, "--resume")
    assert rc == 2 and "made by `ldt train-vae`, not by `ldt train dt`" in err, err
    rc, err = cli(capsys, "train", "bc", "--dataset", latent, "--out", ckpt, *DT_TINY, "--resume")
    assert rc == 2 and "made by `ldt train dt`, not by `ldt train bc`" in err, err
    assert tree_hash(vae) == before


def test_4_eval_out_refuses_a_file_it_did_not_write(ckpt, tmp_path, capsys):
    before = tree_hash(ckpt)
    target = ckpt / "config.json"
    argv = ["eval", "--policy", "random", "--episodes", "1", "--max-steps", "5"]
    rc, err = cli(capsys, *argv, "--out", target)
    assert rc == 2 and f"--out {target}: exists and was not written by `ldt eval`" in err and "--force" in err
    # a folder is refused before any episode runs (the progress bar never starts)
    rc, err = cli(capsys, *argv, "--out", ckpt)
    assert rc == 2 and f"--out {ckpt}: is a folder" in err, err
    assert tree_hash(ckpt) == before
    # its own file it may rewrite; a foreign one only with --force
    mine = tmp_path / "eval.json"
    assert cli(capsys, *argv, "--out", mine)[0] == 0
    assert cli(capsys, *argv, "--out", mine, "--seed", "7")[0] == 0
    assert json.loads(mine.read_text())["episodes"] == 1
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"mean": 1}')
    assert cli(capsys, *argv, "--out", foreign)[0] == 2
    assert foreign.read_text() == '{"mean": 1}'
    assert cli(capsys, *argv, "--out", foreign, "--force")[0] == 0
    assert json.loads(foreign.read_text())["ldt_kind"] == "eval"


def test_pull_refuses_a_folder_it_did_not_make_and_never_copies_a_marker(loopback_hub, ckpt, tmp_path, capsys):
    from ldt.hub.pushing import push

    hub_ready = copy_tree(ckpt, tmp_path / "dt")  # its inputs named by Hub id, as after `ldt push --with-inputs`
    edit_json(hub_ready / "config.json", lambda c: {**c, "dataset": {"repo_id": "ldt-user/lat", "revision": "0" * 40},
                                                     "encoder": {"repo_id": "ldt-user/vae", "revision": "0" * 40,
                                                                 "hash": "f" * 64}})
    push(hub_ready, "ldt-user/dt")  # the folder's marker stays local: it is not pushed
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    before = tree_hash(mine)
    rc, err = cli(capsys, "pull", "ldt-user/dt", "--out", mine)
    assert rc == 2 and f"--out {mine}: already exists and was not made by ldt" in err, err
    assert tree_hash(mine) == before
    out = tmp_path / "pulled"
    assert cli(capsys, "pull", "ldt-user/dt", "--out", out)[0] == 0
    assert read_marker(out)["kind"] == "pull"
    assert (out / "model.safetensors").read_bytes() == (hub_ready / "model.safetensors").read_bytes()
    rc, err = cli(capsys, "pull", "ldt-user/dt", "--out", out)
    assert rc == 2 and "already exists and holds an `ldt pull` output" in err, err


# ---------------------------------------------------------------- silently wrong (cases 5-8)


def test_5_resume_with_another_encoders_dataset_is_refused(latent, ckpt, tmp_path, capsys):
    run = copy_tree(ckpt, tmp_path / "run")
    other_encoder = write_latent_dataset(tmp_path / "other_enc", [40, 30], dim=8,
                                         encoder={"repo_id": "local/vae-other", "hash": "e" * 64})
    other_data = write_latent_dataset(tmp_path / "other_data", [40, 30], dim=8, seed=1)
    before = tree_hash(run)
    rc, err = cli(capsys, "train", "dt", "--dataset", other_encoder, "--out", run, "--resume", "--steps", "30")
    assert rc == 2 and "--resume" in err and "encoder changed since the first run" in err, err
    rc, err = cli(capsys, "train", "dt", "--dataset", other_data, "--out", run, "--resume", "--steps", "30")
    assert rc == 2 and "dataset changed since the first run" in err, err
    assert tree_hash(run) == before
    # the same content under another path is the same input: the resume goes on
    same = copy_tree(latent, tmp_path / "moved")
    assert cli(capsys, "train", "dt", "--dataset", same, "--out", run, "--resume", "--steps", "30")[0] == 0
    assert json.loads((run / "config.json").read_text())["steps"] == 30


@pytest.mark.parametrize("column", ["observation.latent", "return_to_go", "action"])
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_6_non_finite_data_is_refused_naming_column_episode_and_frame(latent, tmp_path, capsys, column, value):
    bad = copy_tree(latent, tmp_path / "bad")
    set_latent_value(bad, column, row=40 + 3, value=value)  # episode 1 (rows 40..69), frame 3
    before = tree_hash(bad)
    out = tmp_path / "ck"
    rc, err = cli(capsys, "train", "dt", "--dataset", bad, "--out", out, *DT_TINY, "--steps", "5")
    assert rc == 2 and f"column {column!r}" in err and "episode 1 frame 3" in err, err
    assert tree_hash(bad) == before
    assert not out.exists()  # refused while reading: no folder was made
    # not stuck: the same --out takes a good run
    assert cli(capsys, "train", "dt", "--dataset", latent, "--out", out, *DT_TINY, "--steps", "5")[0] == 0


@pytest.mark.parametrize("verb", [["train-world-model", "--preset", "tiny", "--steps", "5", "--threads", "1"],
                                  ["train", "td3bc", "--preset", "tiny", "--steps", "5"]])
def test_6_a_non_finite_reward_is_refused_by_the_learners_that_read_rewards(latent, tmp_path, capsys, verb):
    bad = copy_tree(latent, tmp_path / "bad")
    set_latent_value(bad, "next.reward", row=40 + 3, value=float("nan"))
    before = tree_hash(bad)
    rc, err = cli(capsys, *verb, "--dataset", bad, "--out", tmp_path / "ck")
    assert rc == 2 and "next.reward is not finite at row 43" in err, err
    assert tree_hash(bad) == before


def test_6_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(latent, tmp_path, capsys, monkeypatch):
    from ldt.models.dt import DecisionTransformer

    out = tmp_path / "ck"
    assert cli(capsys, "train", "dt", "--dataset", latent, "--out", out, *DT_TINY, "--steps", "100")[0] == 0
    def published():  # the checkpoint and its training state (the resumed run's tensorboard log may grow)
        return {k: v for k, v in tree_hash(out).items() if not k.startswith("logs/")}

    good = published()
    real, calls = DecisionTransformer.forward, []

    def diverge(self, batch):  # a run that blows up 30 steps after the resume (weights still finite)
        calls.append(1)
        pred = real(self, batch)
        return pred * float("nan") if len(calls) > 30 else pred

    monkeypatch.setattr(DecisionTransformer, "forward", diverge)
    rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", out, "--resume", "--steps", "300")
    assert rc == 2 and "non-finite loss at step 131" in err and "last good checkpoint is kept" in err, err
    assert published() == good  # the save at step 200 never happened; nothing NaN was published
    weights = load_file(out / "model.safetensors")
    assert all(torch.isfinite(w).all() for w in weights.values())


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_7_non_finite_target_return_is_refused_at_parse_time(latent, ckpt, tmp_path, capsys, value):
    out = tmp_path / "ck"
    rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", out, f"--target-return={value}")
    assert rc == 2 and err.endswith(f"argument --target-return: must be a finite number, got '{value}'"), err
    assert not out.exists()
    rc, err = cli(capsys, "eval", "--policy", ckpt, "--episodes", "1", f"--target-return={value}")
    assert rc == 2 and "argument --target-return: must be a finite number" in err, err


def test_7_a_checkpoint_with_a_nan_target_return_is_refused_naming_its_config(ckpt, tmp_path, capsys):
    bad = copy_tree(ckpt, tmp_path / "bad")
    edit_json(bad / "config.json", lambda c: {**c, "target_return": float("nan")})
    rc, err = cli(capsys, "eval", "--policy", bad, "--episodes", "1", "--max-steps", "5")
    assert rc == 2 and f"{bad / 'config.json'}: target_return is nan" in err, err


@pytest.mark.parametrize("argv, flag", [
    (["train", "dt", "--steps", "0"], "--steps"),
    (["train", "dt", "--steps", "-5"], "--steps"),
    (["train", "dt", "--hidden-size", "0"], "--hidden-size"),
    (["train", "bc", "--context", "0"], "--context"),
    (["train", "dt", "--batch-size", "0"], "--batch-size"),
    (["train", "dt", "--seed", "-1"], "--seed"),
    (["train", "dt", "--threads", "-1"], "--threads"),
    (["train-vae", "--steps", "0"], "--steps"),
    (["train-vae", "--batch-size", "0"], "--batch-size"),
    (["train-vae", "--latent-channels", "0"], "--latent-channels"),
    (["train-vae", "--frame-stride", "0"], "--frame-stride"),
    (["train-vae", "--seed", "-1"], "--seed"),
    (["encode", "--vae", "x", "--batch-size", "0"], "--batch-size"),
    (["encode", "--vae", "x", "--threads", "-1"], "--threads"),
    (["collect", "--behaviour", "random", "--episodes", "0"], "--episodes"),
    (["collect", "--behaviour", "random", "--episodes", "1", "--seed", "-1"], "--seed"),
    (["eval", "--policy", "random", "--episodes", "0"], "--episodes"),
    (["eval", "--policy", "random", "--seed", "-3"], "--seed"),
    (["train-policy", "ppo", "--timesteps", "0"], "--timesteps"),
    (["train-policy", "ppo-lstm", "--n-envs", "0"], "--n-envs"),
    (["train-policy", "ppo", "--seed", "-1"], "--seed"),
])
def test_8_counts_sizes_and_seeds_are_checked_at_parse_time(latent, tmp_path, capsys, argv, flag):
    out = tmp_path / "out"
    if argv[0] in ("train", "train-vae", "encode"):
        argv = [*argv, "--dataset", str(latent)]
    if argv[0] != "eval":
        argv = [*argv, "--out", str(out)]
    rc, err = cli(capsys, *argv)
    assert rc == 2 and f"argument {flag}: must be >= " in err, err
    assert not out.exists()


# ---------------------------------------------------------------- tracebacks that are now one line


def test_corrupt_weights_are_one_line_naming_the_file(ckpt, vae, raw, tmp_path, capsys):
    bad = copy_tree(ckpt, tmp_path / "dt")
    truncate(bad / "model.safetensors")
    rc, err = cli(capsys, "eval", "--policy", bad, "--episodes", "1", "--max-steps", "5")
    assert rc == 2 and f"{bad / 'model.safetensors'}: corrupt weights file" in err, err
    bad_vae = copy_tree(vae, tmp_path / "vae")
    (bad_vae / "model.safetensors").write_bytes(os.urandom(4096))
    rc, err = cli(capsys, "encode", "--dataset", raw, "--vae", bad_vae, "--out", tmp_path / "lat")
    assert rc == 2 and f"{bad_vae / 'model.safetensors'}: corrupt weights file" in err, err
    assert not (tmp_path / "lat").exists()


def test_truncated_optimizer_state_on_resume_is_one_line(ckpt, latent, tmp_path, capsys):
    run = copy_tree(ckpt, tmp_path / "run")
    truncate(run / "training_state" / "optimizer.bin")
    rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", run, "--resume", "--steps", "30")
    assert rc == 2 and f"{run / 'training_state'}: unreadable training state" in err, err


@pytest.mark.parametrize("video", ["truncated", "random bytes"])
def test_corrupt_video_is_one_line_naming_the_mp4(raw, vae, tmp_path, capsys, video):
    bad = copy_tree(raw, tmp_path / "raw")
    mp4 = sorted(bad.glob("videos/**/*.mp4"))[0]
    truncate(mp4, 0.3) if video == "truncated" else mp4.write_bytes(os.urandom(mp4.stat().st_size))
    rc, err = cli(capsys, "encode", "--dataset", bad, "--vae", vae, "--out", tmp_path / "lat")
    assert rc == 2 and f"{mp4}: unreadable video" in err, err
    out = tmp_path / "vae"
    rc, err = cli(capsys, "train-vae", "--dataset", bad, "--out", out, "--preset", "tiny", "--steps", "2")
    assert rc == 2 and f"{mp4}: unreadable video" in err, err
    assert not out.exists()  # a start that failed before its first save removes the folder it made


@pytest.mark.parametrize("damage, names", [
    ("ldt.json is a list", "meta/ldt.json"),
    ("info.json is not JSON", "meta/info.json"),
    ("info.json has no features", "meta/info.json"),
    ("info.json shape disagrees with the parquet", "meta/info.json"),
    ("a parquet file is truncated", ".parquet"),
])
def test_corrupt_dataset_metadata_is_one_line_naming_the_file(latent, tmp_path, capsys, damage, names):
    bad = copy_tree(latent, tmp_path / "bad")
    info = bad / "meta" / "info.json"
    if damage == "ldt.json is a list":
        (bad / "meta" / "ldt.json").write_text("[1, 2]")
    elif damage == "info.json is not JSON":
        info.write_text('{"features": {,}')
    elif damage == "info.json has no features":
        edit_json(info, lambda d: {k: v for k, v in d.items() if k != "features"})
    elif damage == "info.json shape disagrees with the parquet":
        edit_json(info, lambda d: {**d, "features": {**d["features"], "observation.latent": {
            **d["features"]["observation.latent"], "shape": [4]}}})
    else:
        truncate(sorted(bad.glob("data/*/*.parquet"))[0])
    before = tree_hash(bad)
    rc, err = cli(capsys, "train", "dt", "--dataset", bad, "--out", tmp_path / "ck", *DT_TINY, "--steps", "5")
    assert rc == 2 and names in err and str(bad) in err, err
    assert tree_hash(bad) == before


def test_a_dataset_with_no_episodes_is_one_line(vae, tmp_path, capsys):
    empty = write_raw_dataset(tmp_path / "empty", episodes=0, steps=5)
    before = tree_hash(empty)
    rc, err = cli(capsys, "encode", "--dataset", empty, "--vae", vae, "--out", tmp_path / "lat")
    assert rc == 2 and f"{empty}: no parquet files" in err, err
    rc, err = cli(capsys, "train-vae", "--dataset", empty, "--out", tmp_path / "v", "--preset", "tiny")
    assert rc == 2 and f"{empty}: no parquet files" in err, err
    assert tree_hash(empty) == before and not (tmp_path / "lat").exists() and not (tmp_path / "v").exists()


def test_a_wrong_type_in_a_config_is_one_line_naming_file_and_field(ckpt, vae, latent, raw, tmp_path, capsys):
    dt = copy_tree(ckpt, tmp_path / "dt")
    edit_json(dt / "config.json", lambda c: {**c, "context": "abc"})
    rc, err = cli(capsys, "eval", "--policy", dt, "--episodes", "1", "--max-steps", "5")
    assert rc == 2 and f"{dt / 'config.json'}: context must be int, got 'abc'" in err, err
    edit_json(dt / "training_state" / "config.json", lambda c: {**c, "batch_size": 1.5})
    rc, err = cli(capsys, "train", "dt", "--dataset", latent, "--out", dt, "--resume", "--steps", "30")
    assert rc == 2 and f"{dt / 'training_state' / 'config.json'}: batch_size must be int, got 1.5" in err, err
    v = copy_tree(vae, tmp_path / "vae")
    edit_json(v / "config.json", lambda c: {**c, "steps": "many"})
    rc, err = cli(capsys, "train-vae", "--dataset", raw, "--out", v, "--resume")
    assert rc == 2 and f"{v / 'config.json'}: steps must be int, got 'many'" in err, err


def test_eval_of_a_missing_folder_says_so(tmp_path, capsys):
    rc, err = cli(capsys, "eval", "--policy", "./nodir/ckpt", "--episodes", "1")
    assert rc == 2 and "./nodir/ckpt: no such folder" in err, err


# ---------------------------------------------------------------- stuck states


def test_a_killed_encodes_hidden_temporary_folder_is_removed_by_the_next_run(raw, vae, tmp_path, capsys):
    out = tmp_path / "lat"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that is surely gone
    stale = tmp_path / f".lat.tmp-{dead.pid}"
    (stale / "data").mkdir(parents=True)
    (stale / "data" / "half.parquet").write_bytes(b"PAR1")
    assert cli(capsys, "encode", "--dataset", raw, "--vae", vae, "--out", out)[0] == 0
    assert not stale.exists() and read_marker(out)["kind"] == "encode"
    before = tree_hash(out)
    rc, err = cli(capsys, "encode", "--dataset", raw, "--vae", vae, "--out", out)
    assert rc == 2 and "already exists and holds an `ldt encode` output" in err
    assert tree_hash(out) == before


@pytest.mark.slow
def test_train_vae_killed_before_its_first_save_restarts_on_rerun_or_resume(raw, tmp_path, capsys):
    out = tmp_path / "vae"
    argv = ["train-vae", "--dataset", raw, "--out", out, "--preset", "tiny", "--steps", "2", "--threads", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "ldt", *map(str, argv)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (out / MARKER).exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "training_state").exists()
    assert cli(capsys, *argv, "--resume")[0] == 0  # a folder with nothing saved: --resume starts it afresh
    assert (out / "training_state" / "state.pt").exists()


# ---------------------------------------------------------------- kill -9 in the middle of a save


def test_a_save_cut_between_its_two_renames_is_put_back_by_the_next_claim(tmp_path):
    from ldt.core import runs

    out = tmp_path / "run"
    has_state = lambda d: (d / "training_state" / "config.json").is_file()  # noqa: E731
    runs.claim(out, "train dt", resume=False, resumable=has_state)
    (out / "training_state").mkdir()
    (out / "training_state" / "config.json").write_text('{"step": 100}')
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    # the kill came after `training_state` was moved aside and before the new copy was renamed in
    os.replace(out / "training_state", out / f".training_state.old-{dead.pid}-1")
    (out / ".training_state.tmp-staging").mkdir()
    (out / ".training_state.tmp-staging" / "config.json").write_text('{"step": 2')
    run = runs.claim(out, "train dt", resume=True, resumable=has_state)
    assert run.resumed and (out / "training_state" / "config.json").read_text() == '{"step": 100}'
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "training_state"]


def test_a_kill_while_the_run_marker_was_written_leaves_a_folder_the_next_run_claims(tmp_path):
    """Seen in the benchmark's kill -9 test: the folder held only the marker's temporary file, and the rerun
    refused it as "not made by ldt"."""
    from ldt.core import runs

    out = tmp_path / "run"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / f".{MARKER}.tmp-{dead.pid}-1").write_text('{"kind": "tr')  # cut mid-write by the kill
    run = runs.claim(out, "train dt", resume=False)
    assert not run.resumed and sorted(p.name for p in out.iterdir()) == [MARKER]
    again = tmp_path / "again"  # the same, rerun with --resume (as `ldt benchmark` reruns a cell whose folder exists)
    again.mkdir()
    (again / f".{MARKER}.tmp-{dead.pid}-1").write_text('{"kind": "tr')
    run = runs.claim(again, "train dt", resume=True)
    assert not run.resumed and sorted(p.name for p in again.iterdir()) == [MARKER]
    with pytest.raises(runs.OutputFolderError, match="no run to resume"):  # nothing there at all: still refused
        runs.claim(tmp_path / "never", "train dt", resume=True)
    other = tmp_path / "theirs"  # a folder with someone else's file is still refused
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(runs.OutputFolderError, match="not made by ldt"):
        runs.claim(other, "train dt", resume=False)


def _run_until_save_hangs(argv: list, n: int, signal_file: Path) -> None:
    """Run ldt with its n-th torch.save hanging half-written (tests/bad_inputs.py), then kill -9 it there."""
    proc = start_hung(argv, signal_file, n)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.slow
def test_kill_9_during_a_train_dt_save_then_resume_matches_an_uninterrupted_run(latent, tmp_path, capsys):
    argv = ["train", "dt", "--dataset", latent, *DT_TINY, "--steps", "250"]  # saves at 100, 200, 250
    whole = tmp_path / "whole"
    assert cli(capsys, *argv, "--out", whole)[0] == 0
    out = tmp_path / "killed"
    # accelerate's save_state calls torch.save a few times per save: hang in the first one of the second save
    per_save = len(list((whole / "training_state").glob("*.bin"))) + len(list(
        (whole / "training_state").glob("*.pkl")))
    _run_until_save_hangs([*argv, "--out", out], per_save + 1, tmp_path / "saving")
    assert json.loads((out / "training_state" / "config.json").read_text())["steps"] == 250
    half_written = Path((tmp_path / "saving").read_text())
    assert ".tmp-" in str(half_written)  # the torn file was in the staging folder, never in training_state/
    assert cli(capsys, *argv, "--out", out, "--resume")[0] == 0
    assert not any(p.name.startswith(".") and ".tmp-" in p.name for p in out.rglob("*"))
    a, b = load_file(whole / "model.safetensors"), load_file(out / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_kill_9_during_a_train_vae_save_then_resume(raw, tmp_path, capsys):
    out = tmp_path / "vae"
    argv = ["train-vae", "--dataset", raw, "--out", out, "--preset", "tiny", "--steps", "40", "--threads", "1"]
    _run_until_save_hangs(argv, 2, tmp_path / "saving")  # state.pt at step 20 done, the one at step 40 torn
    state = torch.load(out / "training_state" / "state.pt", weights_only=False)
    assert state["step"] == 20
    assert cli(capsys, *argv, "--resume")[0] == 0
    state = torch.load(out / "training_state" / "state.pt", weights_only=False)
    assert state["step"] == 40
    assert json.loads((out / "metrics.json").read_text())["steps"] == 40
    assert np.isfinite(json.loads((out / "metrics.json").read_text())["holdout"]["psnr"])
