"""Issue 26: Hub transfers cut half-way (the loopback Hub drops the connection), then the same command rerun.

A push cut at any request leaves the Hub at the previous complete revision (or, cut between lerobot's tag
delete and create, untagged: refused in one line, never half-read); the rerun completes. A pull cut or garbled
mid-file leaves nothing at --out; the rerun gives every file, checked against the Hub's hashes.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from clirun import cli
import torch
from bad_inputs import edit_json, tree_hash
from latent_data import write_latent_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import ldt.hub.errors as hub_errors
from ldt.hub import DATASET_TAG, HubConfig

USER = "ldt-user"
REPO_ID = f"{USER}/lat"
CARD = "---\nlicense: mit\n---\n\n# Tiny latent dataset\n"


def dataset(root: Path, lengths: list[int], seed: int) -> Path:
    """A latent dataset whose recorded inputs are Hub ids (so `ldt push` needs no --with-inputs)."""
    write_latent_dataset(root, lengths, dim=8, seed=seed)
    edit_json(root / "meta" / "ldt.json", lambda m: {
        **m, "source": {"repo_id": f"{USER}/raw", "revision": "0" * 40, "content_hash": "ab" * 32},
        "encoder": {"repo_id": f"{USER}/vae", "hash": "cd" * 32}})
    (root / "README.md").write_text(CARD)
    return root


class _NoWait:
    """The `time` module as huggingface_hub's retry loops see it, without the waits (up to 23 s per request)."""

    def __getattr__(self, name):
        return getattr(time, name)

    @staticmethod
    def sleep(seconds: float) -> None:
        pass


@pytest.fixture
def hub(loopback_hub, monkeypatch):
    """The loopback Hub, with every retry of ldt (2 after the first) and of huggingface_hub kept, minus the waits."""
    import huggingface_hub.file_download
    import huggingface_hub.utils._http

    monkeypatch.setattr(hub_errors, "DEFAULT_CONFIG", HubConfig(retries=2, backoff_s=0.01))
    monkeypatch.setattr(huggingface_hub.utils._http, "time", _NoWait())
    monkeypatch.setattr(huggingface_hub.file_download, "time", _NoWait())
    return loopback_hub


def assert_same_frames(hub_ds: LeRobotDataset, local: Path) -> None:
    ref = LeRobotDataset("local/lat", root=local)
    assert hub_ds.num_episodes == ref.num_episodes and len(hub_ds) == len(ref)
    for i in range(len(ref)):
        assert torch.equal(hub_ds[i]["observation.latent"], ref[i]["observation.latent"]), i


@pytest.mark.slow
@pytest.mark.parametrize("where,method", [("/commit/", None), ("/tag/", "DELETE"), ("/tag/", "POST")],
                         ids=["mid-upload", "tag-delete", "tag-create"])
def test_a_push_cut_half_way_leaves_a_complete_revision_and_the_rerun_completes(hub, tmp_path, capsys, where,
                                                                                 method):
    v1, v2 = dataset(tmp_path / "v1", [20, 15], seed=0), dataset(tmp_path / "v2", [20, 15, 10], seed=1)
    assert cli(capsys, "push", v1, "--repo-id", REPO_ID)[0] == 0
    repo = hub.repo(REPO_ID, "dataset")
    old_head, old_commits, before = repo.branches["main"], len(repo.commits), tree_hash(v2)
    hub.cut_next(100, after_bytes=4096, path_contains=where, method=method)  # the network stays down there
    rc, err = cli(capsys, "push", v2, "--repo-id", REPO_ID)
    assert rc == 2 and err.startswith(f"ldt push: error: pushing dataset {REPO_ID!r}: the connection to the Hub "
                                      "was lost"), err
    assert "run the same `ldt push` again" in err, err
    assert tree_hash(v2) == before  # the local folder is untouched (no push marker either)
    if where == "/commit/":  # nothing was committed: the previous revision, whole, under the tag
        assert repo.branches["main"] == old_head and len(repo.commits) == old_commits
    if method != "POST":  # the tag still names the previous complete commit: lerobot loads that one
        assert repo.tags[DATASET_TAG] == old_head
        assert_same_frames(LeRobotDataset(REPO_ID, root=tmp_path / "read-after-cut"), v1)
    else:  # cut between lerobot's tag delete and create: untagged, which every reader refuses in one line
        assert DATASET_TAG not in repo.tags
        rc, err = cli(capsys, "pull", REPO_ID, "--out", tmp_path / "pulled")
        assert rc == 2 and "v3.0" in err and not (tmp_path / "pulled").exists(), err
    hub.state.clear_faults()
    assert cli(capsys, "push", v2, "--repo-id", REPO_ID)[0] == 0  # the same command, rerun
    assert repo.tags[DATASET_TAG] == repo.branches["main"] != old_head
    assert_same_frames(LeRobotDataset(REPO_ID, root=tmp_path / "read-after-rerun"), v2)


def _hub_files(hub, repo_id: str) -> dict[str, bytes]:
    repo = hub.repo(repo_id, "dataset")
    return repo.commits[repo.tags[DATASET_TAG]].files


@pytest.mark.parametrize("fault", ["cut", "garbled"])
def test_a_pull_cut_or_garbled_mid_file_leaves_nothing_and_the_rerun_is_complete_and_hash_checked(
        hub, tmp_path, capsys, fault):
    assert cli(capsys, "push", dataset(tmp_path / "v1", [20, 15], seed=0), "--repo-id", REPO_ID)[0] == 0
    out = tmp_path / "pulled"
    if fault == "cut":  # every download of the data file stops 100 bytes in, on every retry
        hub.cut_next(1000, after_bytes=100, path_contains="data/chunk-000", method="GET")
    else:  # the right size, the wrong bytes: only a hash check can tell
        hub.corrupt_next(1, path_contains="data/chunk-000")
    rc, err = cli(capsys, "pull", REPO_ID, "--out", out)
    expected = ("the connection to the Hub was lost" if fault == "cut" else
                "data/chunk-000/file-000.parquet does not match the Hub's hash")
    assert rc == 2 and expected in err and "again" in err, err
    assert not out.exists() and not list(tmp_path.glob(".pulled*"))  # nothing half-copied beside it either
    hub.state.clear_faults()
    assert cli(capsys, "pull", REPO_ID, "--out", out)[0] == 0
    want = _hub_files(hub, REPO_ID)
    got = {k: v for k, v in tree_hash(out).items() if k != ".ldt_run.json"}
    assert got == {k: tree_hash_bytes(v) for k, v in want.items()}  # every file, byte for byte
    LeRobotDataset(REPO_ID, root=out)  # and lerobot reads it


def tree_hash_bytes(data: bytes) -> str:
    import hashlib

    return hashlib.sha256(data).hexdigest()


@pytest.mark.slow
def test_a_pull_killed_mid_download_then_rerun_gives_a_complete_hash_checked_folder(hub, tmp_path, capsys):
    import subprocess
    import sys

    assert cli(capsys, "push", dataset(tmp_path / "v1", [20, 15], seed=0), "--repo-id", REPO_ID)[0] == 0
    out = tmp_path / "pulled"
    hub.cut_next(1, after_bytes=100, path_contains="data/chunk-000", method="GET", stall_s=60)
    proc = subprocess.Popen([sys.executable, "-m", "ldt", "pull", REPO_ID, "--out", str(out)], env=hub.env,
                            cwd=Path(__file__).resolve().parent.parent, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        assert hub.state.stalled.wait(120), "the pull never reached the data file"
    finally:
        proc.kill()  # kill -9 while the file is half-downloaded
        proc.wait()
    # nothing at --out, no partial copy beside it; only the dead pull's lock file, which blocks nothing
    assert not out.exists() and [p.name for p in tmp_path.glob(".pulled*")] == [".pulled.ldt-lock"]
    hub.state.clear_faults()
    assert cli(capsys, "pull", REPO_ID, "--out", out)[0] == 0  # the same command, rerun
    assert not list(tmp_path.glob(".pulled*"))
    got = {k: v for k, v in tree_hash(out).items() if k != ".ldt_run.json"}
    assert got == {k: tree_hash_bytes(v) for k, v in _hub_files(hub, REPO_ID).items()}


def test_a_checkpoint_push_cut_mid_upload_leaves_the_previous_weights_and_the_rerun_completes(hub, tmp_path, capsys):
    from safetensors.torch import load_file

    from ldt.policies.latent_policy import load_latent_model

    ck = tmp_path / "dt"
    train = ["train", "dt", "--dataset", dataset(tmp_path / "lat", [30, 20], seed=0), "--out", ck, "--preset", "tiny",
             "--threads", "1"]
    assert cli(capsys, *train, "--steps", "10")[0] == 0
    assert cli(capsys, "push", ck, "--repo-id", f"{USER}/dt", "--with-inputs")[0] == 0
    first = load_file(ck / "model.safetensors")
    assert cli(capsys, *train, "--steps", "20", "--resume")[0] == 0  # new weights to push
    head = hub.repo(f"{USER}/dt").branches["main"]
    hub.cut_next(100, after_bytes=4096, path_contains=f"/api/models/{USER}/dt/commit/")
    rc, err = cli(capsys, "push", ck, "--repo-id", f"{USER}/dt")
    assert rc == 2 and f"pushing model '{USER}/dt': the connection to the Hub was lost" in err, err
    assert hub.repo(f"{USER}/dt").branches["main"] == head  # nothing committed: the previous weights, whole
    model, _ = load_latent_model(f"{USER}/dt")
    assert all(torch.equal(model.state_dict()[k], v) for k, v in first.items())
    hub.state.clear_faults()
    assert cli(capsys, "push", ck, "--repo-id", f"{USER}/dt")[0] == 0
    model, _ = load_latent_model(f"{USER}/dt@{hub.repo(f'{USER}/dt').branches['main']}")
    second = load_file(ck / "model.safetensors")
    assert any(not torch.equal(first[k], second[k]) for k in first)
    assert all(torch.equal(model.state_dict()[k], v) for k, v in second.items())
