"""Hub round trips through a loopback Hub: ldt push, then lerobot's loader / from_pretrained / ldt pull."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from huggingface_hub import HfApi, ModelCard, PyTorchModelHubMixin, constants
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from hub_server import READ_TOKEN
from ldt.cli import main as cli
from ldt.data.contracts import (
    LATENT_KEY,
    RAW_FEATURES,
    RAW_IMAGE_KEY,
    TASK,
    base_meta,
    check_latent_features,
    latent_features,
    read_ldt_meta,
    return_to_go,
    write_ldt_meta,
)
from ldt.hub import DATASET_TAG, HubConfig, HubError, resolve_checkpoint, resolve_dataset
from ldt.hub.pushing import push

USER = "ldt-user"  # the loopback Hub's user for its tokens
LDT_CARD = "---\nlicense: mit\ntags:\n- carracing\n---\n\n# Tiny ldt dataset\n\n| policy | episodes |\n|---|---|\n| random | 2 |\n"


def _episodes(n_episodes: int, n_frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for ep in range(n_episodes):
        rewards = rng.normal(size=n_frames).astype(np.float32)
        rtg = return_to_go(rewards)
        for t in range(n_frames):
            yield ep, t, n_frames, rng, {
                "action": rng.uniform(-1, 1, size=3).astype(np.float32),
                "next.reward": rewards[t:t + 1],
                "next.done": np.array([t == n_frames - 1]),
                "next.truncated": np.array([False]),
                "return_to_go": rtg[t:t + 1],
                "seed": np.array([100 + ep], dtype=np.int64),
                "policy_index": np.array([ep % 2], dtype=np.int64),
                "task": TASK,
            }


def _write(root: Path, features: dict, obs_key: str, make_obs, meta: dict, n_episodes=2, n_frames=12) -> Path:
    ds = LeRobotDataset.create("local/tiny", fps=50, features=features, root=root, use_videos=True)
    for ep, t, n, rng, frame in _episodes(n_episodes, n_frames):
        ds.add_frame({obs_key: make_obs(rng), **frame})
        if t == n - 1:
            ds.save_episode()
    ds.finalize()
    write_ldt_meta(root, meta)
    (root / "README.md").write_text(LDT_CARD)
    return root


def make_raw_dataset(root: Path) -> Path:
    meta = {**base_meta("raw"), "policies": [{"index": 0, "spec": "random"}, {"index": 1, "spec": "pursuit:skill=1"}]}
    return _write(root, RAW_FEATURES, RAW_IMAGE_KEY,
                  lambda rng: rng.integers(0, 256, size=(96, 96, 3), dtype=np.uint8), meta)


def make_latent_dataset(root: Path, dim: int = 8) -> Path:
    meta = {**base_meta("latent"), "latent_dim": dim, "transform": {"size": 64, "grayscale": True},
            "source": {"repo_id": f"{USER}/raw", "revision": "0" * 40, "content_hash": "ab" * 32},
            "encoder": {"repo_id": f"{USER}/vae", "hash": "cd" * 32},
            "policies": [{"index": 0, "spec": "random"}], "seeds": [100, 101]}
    return _write(root, latent_features(dim), LATENT_KEY,
                  lambda rng: rng.normal(size=dim).astype(np.float32), meta)


class TinyNet(torch.nn.Module, PyTorchModelHubMixin, library_name="ldt", tags=["test"]):
    """A stand-in checkpoint: any PyTorchModelHubMixin module takes the same path as the VAE/DT/BC."""

    def __init__(self, hidden: int = 4, dataset: dict | None = None, model_type: str = "bc-mlp"):
        super().__init__()
        self.net = torch.nn.Linear(3, hidden)


def _commits(hub, repo_id: str, repo_type: str) -> int:
    return len(hub.repo(repo_id, repo_type).commits)


def _frames_equal(a: LeRobotDataset, b: LeRobotDataset, keys: list[str]) -> None:
    assert len(a) == len(b) and a.num_episodes == b.num_episodes
    for i in range(len(a)):
        x, y = a[i], b[i]
        for key in keys:
            assert torch.equal(x[key], y[key]), (key, i)


@pytest.mark.slow
def test_raw_dataset_round_trip_loads_with_lerobot(loopback_hub, tmp_path, capsys):
    src = make_raw_dataset(tmp_path / "raw")
    repo_id = f"{USER}/raw"

    assert cli.main(["push", str(src), "--repo-id", repo_id]) == 0
    assert "pushed" in capsys.readouterr().out
    repo = loopback_hub.repo(repo_id, "dataset")
    assert _commits(loopback_hub, repo_id, "dataset") == 2  # the repo's initial commit + exactly one push
    assert repo.tags[DATASET_TAG] == repo.branches["main"]  # the tag lerobot's loader resolves
    head = repo.commits[repo.branches["main"]].files
    assert json.loads(head["meta/ldt.json"]) == read_ldt_meta(src)
    card = head["README.md"].decode()
    assert "LeRobot" in card and "# Tiny ldt dataset" in card and "license: mit" in card  # ldt card inside lerobot's

    # lerobot's own loader, from the id alone
    hub_ds = LeRobotDataset(repo_id, root=tmp_path / "lerobot_copy")
    local = LeRobotDataset("local/tiny", root=src)
    assert hub_ds.revision == DATASET_TAG
    assert set(hub_ds.features) == set(local.features)
    _frames_equal(hub_ds, local, [RAW_IMAGE_KEY, "action", "next.reward", "return_to_go", "seed", "policy_index"])
    assert read_ldt_meta(tmp_path / "lerobot_copy") == read_ldt_meta(src)

    # ldt pull into a folder, and resolve_dataset by id (pinned to the tag's commit)
    assert cli.main(["pull", repo_id, "--out", str(tmp_path / "pulled")]) == 0
    assert read_ldt_meta(tmp_path / "pulled") == read_ldt_meta(src)
    resolved = resolve_dataset(repo_id)
    assert (resolved.repo_id, resolved.revision, resolved.local) == (repo_id, repo.tags[DATASET_TAG], False)
    _frames_equal(LeRobotDataset(repo_id, root=resolved.root), local, [RAW_IMAGE_KEY, "action"])

    # pushing the same folder again changes nothing: no new commit
    push(src, repo_id)
    assert _commits(loopback_hub, repo_id, "dataset") == 2


def test_latent_dataset_keeps_provenance(loopback_hub, tmp_path):
    src = make_latent_dataset(tmp_path / "latent", dim=8)
    repo_id = f"{USER}/latent"
    result = push(src, repo_id)
    assert result.repo_type == "dataset"

    resolved = resolve_dataset(f"{repo_id}@{DATASET_TAG}")
    assert resolved.revision == result.commit
    meta = read_ldt_meta(resolved.root)
    assert meta["source"] == {"repo_id": f"{USER}/raw", "revision": "0" * 40, "content_hash": "ab" * 32}
    assert meta["encoder"] == {"repo_id": f"{USER}/vae", "hash": "cd" * 32}
    assert meta == read_ldt_meta(src)
    hub_ds = LeRobotDataset(repo_id, root=resolved.root)
    check_latent_features(hub_ds.features, repo_id)
    _frames_equal(hub_ds, LeRobotDataset("local/tiny", root=src), [LATENT_KEY, "action", "return_to_go"])


def test_checkpoint_round_trip_from_pretrained(loopback_hub, tmp_path):
    ckpt = tmp_path / "ckpt"
    model = TinyNet(hidden=5, dataset={"repo_id": f"{USER}/latent", "revision": "v3.0"})
    model.save_pretrained(ckpt)
    (ckpt / "eval.json").write_text(json.dumps({"policy": "x", "episodes": 3, "returns": [1, 2, 3],
                                                "mean": 2.0, "std": 0.8}))
    (ckpt / "notes.txt").write_text("stale soon")
    repo_id = f"{USER}/tiny-bc"

    first = push(ckpt, repo_id, private=True)
    assert first.repo_type == "model" and loopback_hub.repo(repo_id).private
    assert _commits(loopback_hub, repo_id, "model") == 2  # one commit for the whole folder

    loaded = TinyNet.from_pretrained(repo_id)
    assert loaded.net.weight.shape == (5, 3)
    assert torch.equal(loaded.net.weight, model.net.weight) and torch.equal(loaded.net.bias, model.net.bias)
    card = ModelCard.load(resolve_checkpoint(repo_id).root / "README.md")
    assert card.data.library_name == "ldt" and card.data.datasets == [f"{USER}/latent"]
    assert card.data.eval_results[0].metric_value == "2.00 +/- 0.80"

    # a re-push mirrors the folder in one more commit: removed files go, changed weights arrive
    (ckpt / "notes.txt").unlink()
    TinyNet(hidden=5).save_pretrained(ckpt)
    second = push(ckpt, repo_id)
    files = loopback_hub.repo(repo_id).commits[second.commit].files
    assert "notes.txt" not in files and _commits(loopback_hub, repo_id, "model") == 3
    resolved = resolve_checkpoint(f"{repo_id}@{first.commit}")  # the old revision stays reachable
    assert resolved.revision == first.commit and (resolved.root / "notes.txt").read_text() == "stale soon"


def test_transient_errors_are_retried(loopback_hub, tmp_path):
    ckpt = tmp_path / "ckpt"
    TinyNet().save_pretrained(ckpt)
    loopback_hub.fail_next(2, 503, "/api/repos/create")
    result = push(ckpt, f"{USER}/retried", config=HubConfig(retries=3, backoff_s=0.01))
    assert loopback_hub.repo(f"{USER}/retried").branches["main"] == result.commit
    assert [s for m, p, s in loopback_hub.state.log if p == "/api/repos/create"] == [503, 503, 200]

    loopback_hub.fail_next(10, 502, "/api/repos/create")
    with pytest.raises(HubError, match="Hub error 502"):
        push(ckpt, f"{USER}/never", config=HubConfig(retries=2, backoff_s=0.01))
    assert (("model", f"{USER}/never") not in loopback_hub.state.repos)


def _cli_error(capsys, argv: list[str]) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err  # one line
    return err


def test_auth_and_not_found_errors(loopback_hub, tmp_path, capsys, monkeypatch):
    ckpt = tmp_path / "ckpt"
    TinyNet().save_pretrained(ckpt)
    push(ckpt, f"{USER}/secret", private=True)

    assert "404" in _cli_error(capsys, ["pull", f"{USER}/no-such-repo", "--out", str(tmp_path / "o1")])
    assert "revision not found" in _cli_error(capsys, ["pull", f"{USER}/secret@nope", "--repo-type", "model"])

    monkeypatch.setenv("HF_TOKEN", "hf_wrong")
    err = _cli_error(capsys, ["push", str(ckpt), "--repo-id", f"{USER}/x"])
    assert "401" in err and "rejected the token" in err

    monkeypatch.setenv("HF_TOKEN", READ_TOKEN)
    err = _cli_error(capsys, ["push", str(ckpt), "--repo-id", f"{USER}/x"])
    assert "403" in err and "permission" in err

    monkeypatch.delenv("HF_TOKEN")
    assert "no Hub token" in _cli_error(capsys, ["push", str(ckpt), "--repo-id", f"{USER}/x"])
    err = _cli_error(capsys, ["pull", f"{USER}/secret", "--repo-type", "model"])  # private, anonymous
    assert "401" in err and "private" in err and f"{USER}/secret" in err

    assert "not a Hub id" in _cli_error(capsys, ["pull", "nonsense", "--out", str(tmp_path / "o2")])
    with pytest.raises(HubError, match="no such folder, and not a Hub id"):
        resolve_dataset(str(tmp_path / "missing-folder"))


def test_offline_uses_cache_and_names_the_pull(loopback_hub, tmp_path, monkeypatch):
    src = make_latent_dataset(tmp_path / "latent", dim=4)
    ckpt = tmp_path / "ckpt"
    TinyNet().save_pretrained(ckpt)
    push(src, f"{USER}/latent")
    push(ckpt, f"{USER}/ckpt")
    online_ds, online_ckpt = resolve_dataset(f"{USER}/latent"), resolve_checkpoint(f"{USER}/ckpt")

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    n_requests = len(loopback_hub.state.log)
    assert resolve_dataset(f"{USER}/latent") == online_ds
    assert resolve_checkpoint(f"{USER}/ckpt") == online_ckpt
    assert TinyNet.from_pretrained(str(online_ckpt.root)).net.weight.shape == (4, 3)
    assert len(loopback_hub.state.log) == n_requests  # nothing went to the network
    with pytest.raises(HubError) as err:
        resolve_dataset(f"{USER}/never-fetched")
    assert f"{USER}/never-fetched" in str(err.value) and f"ldt pull {USER}/never-fetched" in str(err.value)
    assert "HF_HUB_OFFLINE=1" in str(err.value)

    # the same through the real CLI process, where HF_HUB_OFFLINE comes from the environment
    env = {**loopback_hub.env, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([sys.executable, "-m", "ldt", "pull", f"{USER}/never-fetched", "--out",
                           str(tmp_path / "o")], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("ldt pull: error:") and f"ldt pull {USER}/never-fetched" in last
    proc = subprocess.run([sys.executable, "-m", "ldt", "pull", f"{USER}/latent", "--out", str(tmp_path / "o")],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert read_ldt_meta(tmp_path / "o") == read_ldt_meta(src)


@pytest.mark.slow
def test_vae_encode_dt_from_ids_alone(loopback_hub, tmp_path):
    """raw + VAE -> `ldt encode` -> latent -> `ldt train dt` -> DT -> latent policy, every input a Hub id."""
    from ldt.data.contracts import folder_hash
    from ldt.env.factory import make_env
    from ldt.policies import make_policy
    from ldt.policies.latent_policy import load_latent_model
    from ldt.models.vae import VAEGAN
    from ldt.models.vae.configuration_vaegan import preset_config

    torch.manual_seed(0)
    vae = VAEGAN(preset_config("tiny")).eval()
    vae.save_pretrained(tmp_path / "vae")
    vae_commit = push(tmp_path / "vae", f"{USER}/vae").commit
    frames = np.random.default_rng(0).integers(0, 256, size=(5, 96, 96, 3), dtype=np.uint8)
    hub_vae = VAEGAN.from_pretrained(f"{USER}/vae").eval()
    np.testing.assert_array_equal(hub_vae.encode_frames(frames), vae.encode_frames(frames))
    raw_commit = push(make_raw_dataset(tmp_path / "raw"), f"{USER}/raw").commit

    assert cli.main(["encode", "--dataset", f"{USER}/raw", "--vae", f"{USER}/vae", "--out",
                     str(tmp_path / "latent"), "--repo-id", f"{USER}/latent"]) == 0
    meta = read_ldt_meta(tmp_path / "latent")
    assert (meta["source"]["repo_id"], meta["source"]["revision"]) == (f"{USER}/raw", raw_commit)
    assert meta["encoder"]["repo_id"] == f"{USER}/vae" and meta["encoder"]["hash"] == folder_hash(tmp_path / "vae")
    data = push(tmp_path / "latent", f"{USER}/latent")
    pulled = read_ldt_meta(resolve_dataset(f"{USER}/latent").root)
    assert pulled["source"] == meta["source"] and pulled["encoder"] == meta["encoder"]  # provenance survives
    assert vae_commit == loopback_hub.repo(f"{USER}/vae").branches["main"]

    ckpt = tmp_path / "dt"
    assert cli.main(["train", "dt", "--dataset", f"{USER}/latent", "--out", str(ckpt), "--preset", "tiny",
                     "--steps", "2"]) == 0
    config = json.loads((ckpt / "config.json").read_text())
    assert config["dataset"] == {"repo_id": f"{USER}/latent", "revision": data.commit}  # provenance by id
    assert config["encoder"]["repo_id"] == f"{USER}/vae"

    push(ckpt, f"{USER}/dt")
    files = loopback_hub.repo(f"{USER}/dt").commits[loopback_hub.repo(f"{USER}/dt").branches["main"]].files
    assert "config.json" in files and "model.safetensors" in files and not any(
        f.startswith("training_state/") for f in files)  # resume state stays local
    model, resolved = load_latent_model(f"{USER}/dt")
    local, _ = load_latent_model(str(ckpt))
    for (name, a), (_, b) in zip(model.state_dict().items(), local.state_dict().items()):
        assert torch.equal(a, b), name
    card = ModelCard.load(resolved.root / "README.md")
    assert card.data.datasets == [f"{USER}/latent"] and "ldt" in card.data.tags
    assert f'ldt.load_policy("{USER}/dt")' in card.text  # the pushed card's Python loop names the repo id

    # the policy spec is the id: the DT and its encoder (found by id, checked by hash) come from the Hub
    policy = make_policy(f"{USER}/dt")
    env = make_env(max_episode_steps=5)
    obs, _ = env.reset(seed=3)
    policy.reset(env, 3)
    action = policy.act(obs, env)
    assert action.shape == (3,) and action.dtype == np.float32
    env.close()

    # `ldt eval --policy ID` from the id alone
    res_path = tmp_path / "eval.json"
    assert cli.main(["eval", "--policy", f"{USER}/dt", "--episodes", "1", "--max-steps", "8",
                     "--out", str(res_path)]) == 0
    res = json.loads(res_path.read_text())
    assert res["policy"] == f"{USER}/dt" and res["episodes"] == 1 and res["lengths"] == [8]
    assert not set(res["seeds"]) & set(config["train_seeds"])


def test_ppo_checkpoint_round_trip(loopback_hub, tmp_path):
    from dataclasses import replace

    from ldt.policies import make_policy
    from ldt.models.ppo.config import PRESETS
    from ldt.training.ppo import build_model
    from ldt.models.ppo.envs import make_training_env
    from ldt.models.ppo.card import write_card
    from ldt.models.ppo.config import write_config

    cfg = replace(PRESETS["cpu"], n_envs=1, n_steps=16, batch_size=16, norm_reward=False)
    out = tmp_path / "ppo"
    out.mkdir()
    env = make_training_env(cfg)
    model = build_model("ppo", cfg, env)
    model.save(out / "model.zip")
    (out / "checkpoints").mkdir()
    model.save(out / "checkpoints" / "model_0_steps.zip")
    env.close()
    write_card(out, write_config(out, "ppo", "cpu", cfg, "exact", status="done", num_timesteps=0))

    result = push(out, f"{USER}/ppo")
    files = loopback_hub.repo(f"{USER}/ppo").commits[result.commit].files
    assert {"model.zip", "config.json", "README.md"} <= set(files) and "checkpoints/model_0_steps.zip" not in files
    policy = make_policy(f"ppo:{USER}/ppo")
    for a, b in zip(policy.model.policy.parameters(), model.policy.parameters()):
        assert torch.equal(a.cpu(), b.cpu())
    assert ModelCard.load(resolve_checkpoint(f"{USER}/ppo").root / "README.md").data.library_name == "stable-baselines3"


def test_untagged_dataset_and_unreachable_hub(loopback_hub, tmp_path, monkeypatch):
    import ldt.hub.errors

    monkeypatch.setattr(ldt.hub.errors, "DEFAULT_CONFIG", HubConfig(retries=1, backoff_s=0.01))
    src = make_latent_dataset(tmp_path / "latent", dim=4)
    api = HfApi()
    api.create_repo(f"{USER}/untagged", repo_type="dataset")
    api.upload_folder(repo_id=f"{USER}/untagged", folder_path=src, repo_type="dataset")  # no v3.0 tag
    with pytest.raises(HubError, match=f"no {DATASET_TAG} tag.*{USER}/untagged@main"):
        resolve_dataset(f"{USER}/untagged")
    assert read_ldt_meta(resolve_dataset(f"{USER}/untagged@main").root) == read_ldt_meta(src)

    push(src, f"{USER}/latent")
    cached = resolve_dataset(f"{USER}/latent")
    # the Hub goes away without HF_HUB_OFFLINE: a cached id still resolves, an uncached one says why
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{sock.getsockname()[1]}"
    monkeypatch.setattr(constants, "ENDPOINT", dead)
    monkeypatch.setattr(constants, "HUGGINGFACE_CO_URL_TEMPLATE", dead + "/{repo_id}/resolve/{revision}/{filename}")
    assert resolve_dataset(f"{USER}/latent") == cached
    with pytest.raises(HubError, match=f"cannot reach the Hub at {dead}"):
        resolve_checkpoint(f"{USER}/never-fetched")


@pytest.mark.slow
def test_local_inputs_are_pushed_by_id_and_the_policy_runs_from_its_id_alone(loopback_hub, tmp_path, capsys):
    """Issue 11.1: trained on local folders; push refuses a local input, then VAE and DT go up and, in a fresh
    HF_HOME with every local folder deleted, `ldt eval --policy ID` works from the id alone."""
    import shutil

    from ldt.data.contracts import dataset_hash, folder_hash
    from ldt.hub.provenance import MARKER
    from ldt.models.vae import VAEGAN
    from ldt.models.vae.configuration_vaegan import preset_config

    torch.manual_seed(0)
    work = tmp_path / "work"
    raw, vae, latent, dt = make_raw_dataset(work / "raw"), work / "vae", work / "latent", work / "dt"
    cfg = preset_config("tiny")
    cfg.dataset = {"repo_id": str(raw), "revision": None}  # what `ldt train-vae` records for a local folder
    VAEGAN(cfg).eval().save_pretrained(vae)
    assert cli.main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(latent)]) == 0
    assert cli.main(["train", "dt", "--dataset", str(latent), "--out", str(dt), "--preset", "tiny",
                     "--steps", "2"]) == 0
    local_config = json.loads((dt / "config.json").read_text())
    assert local_config["encoder"]["hash"] == folder_hash(vae)
    capsys.readouterr()

    # a local input that was never pushed: refused in one line naming the push to run first
    err = _cli_error(capsys, ["push", str(vae), "--repo-id", f"{USER}/vae"])
    assert f"ldt push {raw} --repo-id {USER}/raw" in err and "--with-inputs" in err
    assert ("model", f"{USER}/vae") not in loopback_hub.state.repos  # nothing was uploaded
    err = _cli_error(capsys, ["push", str(dt), "--repo-id", f"{USER}/dt"])
    assert f"ldt push {latent} --repo-id {USER}/latent" in err

    # VAE (with its raw dataset), then the DT (with its latent dataset): each names its inputs by id + revision
    assert cli.main(["push", str(vae), "--repo-id", f"{USER}/vae", "--with-inputs"]) == 0
    assert cli.main(["push", str(dt), "--repo-id", f"{USER}/dt", "--with-inputs"]) == 0
    capsys.readouterr()
    heads = {name: loopback_hub.repo(f"{USER}/{name}", kind).branches["main"]
             for name, kind in (("raw", "dataset"), ("vae", "model"), ("latent", "dataset"), ("dt", "model"))}
    vae_files = loopback_hub.repo(f"{USER}/vae").commits[heads["vae"]].files
    vae_dataset = json.loads(vae_files["config.json"])["dataset"]
    assert (vae_dataset["repo_id"], vae_dataset["revision"]) == (f"{USER}/raw", heads["raw"])
    assert vae_dataset["hash"] == dataset_hash(raw) and "local" not in vae_dataset
    assert MARKER not in vae_files and json.loads((vae / MARKER).read_text())["revision"] == heads["vae"]
    latent_meta = json.loads(loopback_hub.repo(f"{USER}/latent", "dataset").commits[heads["latent"]]
                             .files["meta/ldt.json"])
    assert (latent_meta["source"]["repo_id"], latent_meta["source"]["revision"]) == (f"{USER}/raw", heads["raw"])
    assert (latent_meta["encoder"]["repo_id"], latent_meta["encoder"]["revision"]) == (f"{USER}/vae", heads["vae"])
    dt_files = loopback_hub.repo(f"{USER}/dt").commits[heads["dt"]].files
    pushed = json.loads(dt_files["config.json"])
    assert (pushed["dataset"]["repo_id"], pushed["dataset"]["revision"]) == (f"{USER}/latent", heads["latent"])
    assert (pushed["encoder"]["repo_id"], pushed["encoder"]["revision"]) == (f"{USER}/vae", heads["vae"])
    assert pushed["encoder"]["hash"] == latent_meta["encoder"]["hash"]  # the pushed VAE's hash, in both
    assert json.loads((dt / "config.json").read_text()) == local_config  # the local folder is untouched

    # the card carries the Hub's fields (read back by huggingface_hub itself)
    card = ModelCard.load(resolve_checkpoint(f"{USER}/dt").root / "README.md").data
    assert card.license == "apache-2.0" and card.pipeline_tag == "reinforcement-learning"
    assert card.base_model == f"{USER}/vae" and card.datasets == [f"{USER}/latent", f"{USER}/raw"]
    assert {"ldt", "dt", "offline-rl"} <= set(card.tags)

    # `ldt eval --policy DIR` leaves the folder alone; with --update-card its result goes into the card (model-index)
    local_eval = tmp_path / "local_eval.json"
    card_before = (dt / "README.md").read_bytes()
    assert cli.main(["eval", "--policy", str(dt), "--episodes", "1", "--max-steps", "6", "--out",
                     str(local_eval)]) == 0
    assert (dt / "README.md").read_bytes() == card_before
    assert cli.main(["eval", "--policy", str(dt), "--episodes", "1", "--max-steps", "6", "--out",
                     str(local_eval), "--update-card"]) == 0
    ev = json.loads(local_eval.read_text())
    local_card = ModelCard.load(dt / "README.md").data
    result = local_card.eval_results[0]
    assert (result.metric_type, result.dataset_config) == ("mean_reward", "max_steps=6")
    assert result.metric_value == f"{ev['mean']:.2f} +/- {ev['std']:.2f}"
    assert local_card.base_model is None and local_card.license == "apache-2.0"  # the VAE is a local folder here

    # another machine: a fresh HF_HOME, none of the local folders
    shutil.rmtree(work)
    home = tmp_path / "fresh_home"
    env = {**loopback_hub.env, "HF_HOME": str(home), "HF_HUB_CACHE": str(home / "hub"),
           "HF_LEROBOT_HOME": str(home / "lerobot")}
    out = tmp_path / "eval.json"
    proc = subprocess.run([sys.executable, "-m", "ldt", "eval", "--policy", f"{USER}/dt", "--episodes", "1",
                           "--max-steps", "6", "--out", str(out)], env=env, capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(out.read_text())
    assert res["policy"] == f"{USER}/dt" and res["lengths"] == [6]
    assert (home / "hub" / f"models--{USER}--vae").is_dir()  # the encoder came by its id


def test_a_mopo_checkpoint_pushes_its_world_model_as_an_input(loopback_hub, tmp_path, capsys):
    """Issue 38: mopo's world model is an input like its dataset and encoder: `push --with-inputs` pushes it (and
    its own inputs) and the pushed config.json names it by id, commit and the pushed copy's content hash."""
    from ldt.data.contracts import folder_hash
    from ldt.hub.provenance import MARKER
    from ldt.models.vae import VAEGAN
    from ldt.models.vae.configuration_vaegan import preset_config

    torch.manual_seed(0)
    work = tmp_path / "work"
    raw, vae, latent = make_raw_dataset(work / "raw"), work / "vae", work / "latent"
    wm, mopo = work / "wm", work / "mopo"
    cfg = preset_config("tiny")
    cfg.dataset = {"repo_id": str(raw), "revision": None}
    VAEGAN(cfg).eval().save_pretrained(vae)
    assert cli.main(["encode", "--dataset", str(raw), "--vae", str(vae), "--out", str(latent)]) == 0
    assert cli.main(["train-world-model", "--dataset", str(latent), "--out", str(wm), "--preset", "tiny",
                     "--steps", "10", "--threads", "1"]) == 0
    assert cli.main(["train", "mopo", "--dataset", str(latent), "--world-model", str(wm), "--out", str(mopo),
                     "--preset", "tiny", "--steps", "3"]) == 0
    capsys.readouterr()
    err = _cli_error(capsys, ["push", str(mopo), "--repo-id", f"{USER}/mopo"])  # a local input: refused first
    assert "--with-inputs" in err and ("model", f"{USER}/mopo") not in loopback_hub.state.repos
    assert cli.main(["push", str(vae), "--repo-id", f"{USER}/vae", "--with-inputs"]) == 0
    assert cli.main(["push", str(mopo), "--repo-id", f"{USER}/mopo", "--with-inputs"]) == 0
    head = loopback_hub.repo(f"{USER}/mopo").branches["main"]
    pushed = json.loads(loopback_hub.repo(f"{USER}/mopo").commits[head].files["config.json"])
    rec = pushed["world_model"]
    assert rec["repo_id"] == f"{USER}/wm" and rec["revision"] == loopback_hub.repo(f"{USER}/wm").branches["main"]
    # the pushed world model's own hash (its config names its dataset by id now), which its marker records
    marker = json.loads((wm / MARKER).read_text())
    assert rec["hash"] == marker["hash"] and marker["local_hash"] == folder_hash(wm) and "local" not in rec
    wm_config = json.loads(loopback_hub.repo(f"{USER}/wm").commits[rec["revision"]].files["config.json"])
    assert wm_config["dataset"]["repo_id"] == pushed["dataset"]["repo_id"] == f"{USER}/latent"


def test_which_recorded_inputs_count_as_local(tmp_path):
    """A record with no revision, `local: true`, or a path is local; a Hub id with its commit is not."""
    from ldt.hub.ids import Resolved
    from ldt.hub.provenance import inputs_of

    folder = tmp_path / "vae"
    folder.mkdir()
    meta = {"source": {"repo_id": f"{USER}/raw", "revision": "a" * 40, "content_hash": "0" * 64},
            "encoder": {"repo_id": str(folder), "revision": None, "hash": "1" * 64},
            "policies": [{"index": 0, "spec": "random"},
                         {"index": 1, "spec": f"ppo:{USER}/ppo", "checkpoint": {"repo_id": f"{USER}/ppo",
                                                                              "hash": "2" * 64}},
                         {"index": 2, "spec": "ppo:runs/ppo", "checkpoint": {"repo_id": "runs/ppo",
                                                                           "revision": None, "local": True}}]}
    found = {inp.label: inp.is_local() for inp in inputs_of(meta, "dataset")}
    assert found == {"source dataset": False, "encoder": True, f"behaviour policy 1 (ppo:{USER}/ppo)": False,
                     "behaviour policy 2 (ppo:runs/ppo)": True}
    assert [i.label for i in inputs_of({"dataset": {"repo_id": "x/y", "revision": None}}, "model")] == [
        "training dataset"]
    record = Resolved(repo_id="vae", root=folder).record("3" * 64)
    assert record == {"repo_id": str(folder), "revision": None, "hash": "3" * 64, "local": True}
    assert Resolved(repo_id=f"{USER}/vae", root=folder, revision="c" * 40, local=False).record() == {
        "repo_id": f"{USER}/vae", "revision": "c" * 40}


def test_push_with_inputs_never_clobbers_another_projects_repo(loopback_hub, tmp_path, capsys):
    """Issue 36: project A pushes NS/latent and NS/vae; project B's `push --with-inputs` used to push its own
    latent/ and vae/ over them. Now the same content is reused, another artefact is refused naming a free id (A's
    revision unchanged), and --inputs-prefix / --input-repo name B's repos; every repo pushed is printed."""
    import shutil

    legacy = Path(__file__).parent / "fixtures" / "legacy"
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(legacy / "raw", a / "raw")
    make_raw_dataset(b / "raw")  # another project's data, encoded by a copy of the same VAE
    for root in (a, b):
        shutil.copytree(legacy / "vae", root / "vae")
        # both VAEs name A's raw dataset as what they were trained on: one content, whichever project holds it
        config = json.loads((root / "vae" / "config.json").read_text())
        (root / "vae" / "config.json").write_text(json.dumps({**config, "dataset": {"repo_id": str(a / "raw"),
                                                                                   "revision": None}}))
        assert cli.main(["encode", "--dataset", str(root / "raw"), "--vae", str(root / "vae"), "--out",
                         str(root / "latent")]) == 0
        assert cli.main(["train", "dt", "--dataset", str(root / "latent"), "--out", str(root / "dt"),
                         "--preset", "tiny", "--steps", "2", "--hidden-size", "16", "--n-layer", "1"]) == 0
    capsys.readouterr()
    assert cli.main(["push", str(a / "dt"), "--repo-id", f"{USER}/dt", "--with-inputs"]) == 0
    printed = capsys.readouterr().out
    assert f"pushed dataset {USER}/latent @" in printed and f"pushed model {USER}/vae @" in printed
    assert f"pushed model {USER}/dt @" in printed
    latent_head = loopback_hub.repo(f"{USER}/latent", "dataset").branches["main"]
    vae_commits = _commits(loopback_hub, f"{USER}/vae", "model")

    err = _cli_error(capsys, ["push", str(b / "dt"), "--repo-id", f"{USER}/byo-dt", "--with-inputs"])
    assert f"would go to {USER}/latent, which holds another dataset" in err and "refusing to overwrite it" in err
    assert f"--input-repo latent={USER}/latent-" in err  # a free id, checked on the Hub
    assert loopback_hub.repo(f"{USER}/latent", "dataset").branches["main"] == latent_head
    assert ("model", f"{USER}/byo-dt") not in loopback_hub.state.repos

    assert cli.main(["push", str(b / "dt"), "--repo-id", f"{USER}/byo-dt", "--with-inputs",
                     "--inputs-prefix", "byo-"]) == 0
    printed = capsys.readouterr().out
    assert f"pushed dataset {USER}/byo-latent @" in printed and f"pushed model {USER}/byo-dt @" in printed
    assert loopback_hub.repo(f"{USER}/latent", "dataset").branches["main"] == latent_head  # A's data untouched
    b_config = json.loads(loopback_hub.repo(f"{USER}/byo-dt").commits[
        loopback_hub.repo(f"{USER}/byo-dt").branches["main"]].files["config.json"])
    assert b_config["dataset"]["repo_id"] == f"{USER}/byo-latent"
    assert _commits(loopback_hub, f"{USER}/vae", "model") == vae_commits  # B's identical VAE was never re-pushed
