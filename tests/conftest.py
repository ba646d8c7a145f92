"""Shared pytest fixtures for ldt's tests (each block names the issue that owns it)."""

from __future__ import annotations

import os
import secrets
import sys
from pathlib import Path

import pytest
import torch


# ---- every test: one torch thread ----------------------------------------------------------------
@pytest.fixture(autouse=True)
def one_thread():
    """The CI box has 2 cores shared with other jobs: one thread is faster than two fighting, and it is
    what `ldt eval` and `reproduce` run with. Restored after each test (some verbs set their own)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

# ---- issue 22 (engine): one Ray token for the whole session ----------------------------------------
# Ray 2.61 refuses a cluster without a token, and its core reads RAY_AUTH_TOKEN once per process: two Ray tests
# with tokens of their own (tests/test_engine_ray.py, tests/test_benchmark_engine.py) in one pytest run left the
# second one's clients refused (InvalidAuthToken). Every cluster and client of this session uses this one.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

# ---- issue 7 (hub): a loopback Hub and a client pointed at it -------------------------------------
sys.path.insert(0, str(Path(__file__).parent))  # so tests can `import hub_server`

from hub_server import WRITE_TOKEN, LoopbackHub  # noqa: E402


@pytest.fixture
def loopback_hub(tmp_path, monkeypatch):
    """A fresh in-memory Hub on 127.0.0.1, with this process's huggingface_hub and lerobot pointed at it.

    huggingface_hub and lerobot read HF_ENDPOINT, HF_HUB_OFFLINE and their cache paths once, at import,
    which happened at collection: so the module constants are patched here, and the environment is set
    for subprocesses (`hub.env`). Caches and the token file live in tmp_path, never in $HOME.
    """
    import huggingface_hub.hf_api
    import lerobot.datasets.dataset_metadata as lerobot_meta
    import lerobot.datasets.lerobot_dataset as lerobot_dataset
    from huggingface_hub import constants

    home = tmp_path / "hf_home"
    with LoopbackHub() as hub:
        monkeypatch.setattr(constants, "ENDPOINT", hub.endpoint)
        monkeypatch.setattr(constants, "HUGGINGFACE_CO_URL_TEMPLATE",
                            hub.endpoint + "/{repo_id}/resolve/{revision}/{filename}")
        monkeypatch.setattr(constants, "HF_HUB_CACHE", str(home / "hub"))
        monkeypatch.setattr(constants, "HF_TOKEN_PATH", str(home / "token"))
        monkeypatch.setattr(constants, "HF_STORED_TOKENS_PATH", str(home / "stored_tokens"))
        monkeypatch.setattr(constants, "HF_HUB_OFFLINE", False)
        # module-level helpers such as `upload_file` (used by RepoCard.push_to_hub) share this instance
        monkeypatch.setattr(huggingface_hub.hf_api.api, "endpoint", hub.endpoint)
        monkeypatch.setattr(lerobot_meta, "HF_LEROBOT_HOME", tmp_path / "lerobot_home")
        monkeypatch.setattr(lerobot_meta, "HF_LEROBOT_HUB_CACHE", tmp_path / "lerobot_home" / "hub")
        monkeypatch.setattr(lerobot_dataset, "HF_LEROBOT_HUB_CACHE", tmp_path / "lerobot_home" / "hub")
        env = {"HF_ENDPOINT": hub.endpoint, "HF_HOME": str(home), "HF_HUB_CACHE": str(home / "hub"),
               "HF_TOKEN": WRITE_TOKEN, "HF_HUB_OFFLINE": "0", "HF_HUB_DISABLE_TELEMETRY": "1",
               "HF_LEROBOT_HOME": str(tmp_path / "lerobot_home")}
        for key, value in env.items():
            monkeypatch.setenv(key, value)
        hub.env = {**os.environ, **env}
        yield hub
# ---- end issue 7 --------------------------------------------------------------------------------


# ---- issue 35 (test lanes): one tiny pipeline per pytest run --------------------------------------
class TinyChain:
    """Folders of one tiny run of the whole chain, made once per pytest run and shared: read them, never write
    into them (a test that edits one works on a copy)."""

    def __init__(self, root: Path):
        self.root = root
        self.raw, self.vae, self.latent, self.dt = (root / n for n in ("raw", "vae", "latent", "dt"))


@pytest.fixture(scope="session")
def tiny_chain(tmp_path_factory) -> TinyChain:
    """collect (two scripted drivers, 2 x 40 steps) -> train-vae (tiny, 4 steps) -> encode -> train dt (tiny)."""
    from ldt.cli.main import main

    chain = TinyChain(tmp_path_factory.mktemp("tiny_chain"))
    steps = [
        ["collect", "--behaviour", "pursuit:skill=1", "--behaviour", "pursuit:skill=0.3", "--episodes", "2",
         "--max-steps", "40", "--seed", "11", "--out", str(chain.raw)],
        ["train-vae", "--dataset", str(chain.raw), "--out", str(chain.vae), "--preset", "tiny", "--steps", "4"],
        ["encode", "--dataset", str(chain.raw), "--vae", str(chain.vae), "--out", str(chain.latent)],
        ["train", "dt", "--dataset", str(chain.latent), "--out", str(chain.dt), "--preset", "tiny", "--steps", "6"],
    ]
    for argv in steps:
        assert main(argv) == 0, argv
    return chain
# ---- end issue 35 ---------------------------------------------------------------------------------


# ---- issue 35 (test lanes): two processes on two cores ---------------------------------------------
# `pytest -n 2` (pytest-xdist, `--dist loadfile` in pyproject.toml): each test file runs whole in one worker, so its
# module fixtures are built once; every Ray test is in tests/test_engine_ray.py, so two clusters never overlap.
# ---- end issue 35 ---------------------------------------------------------------------------------
