"""Issue 23: ldt installed as a wheel (not an editable checkout) collects and trains a VAE, cards included.

The wheel is built offline from a copy of the sources, installed with `--no-deps` into a fresh virtual
environment whose only link to this one is a `.pth` line naming this environment's site-packages (the
dependencies, reused: a plain path line, so the editable install's own `.pth` there is not processed and the
source tree is never on `sys.path`). The verbs then run from an unrelated working directory.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
BANNER = "Gym has been unmaintained"


def _run(cmd, cwd, env, timeout=300):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd[:3]} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    """(the fresh venv's bin folder, its environment variables, the wheel) with the ldt wheel installed."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"  # a copy: the in-tree build's build/ and egg-info never touch the checkout
    shutil.copytree(REPO_ROOT / "ldt", src / "ldt", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO_ROOT / name, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(HF_HUB_OFFLINE="1", PIP_NO_INDEX="1", PIP_DISABLE_PIP_VERSION_CHECK="1", MPLBACKEND="Agg")
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", dist, src],
         cwd=base, env=env)
    (wheel,) = dist.glob("ldt-*.whl")

    venv = base / "venv"
    base_python = Path(sys.base_prefix) / "bin" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    _run([base_python, "-m", "venv", "--without-pip", venv], cwd=base, env=env)
    purelib = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    site = Path(subprocess.check_output([venv / "bin" / "python", "-c", purelib], text=True).strip())
    (site / "ldt_main_site.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # --ignore-installed: this environment's editable ldt is visible through the .pth and must be left alone
    _run([venv / "bin" / "python", "-m", "pip", "install", "--no-deps", "--ignore-installed", "-q", wheel],
         cwd=base, env=env)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return venv / "bin", env, wheel


def test_wheel_carries_the_card_templates(wheel_env):
    names = zipfile.ZipFile(wheel_env[2]).namelist()
    templates = sorted(n for n in names if n.startswith("ldt/cards/templates/"))
    assert templates == [f"ldt/cards/templates/{t}.md" for t in
                         ("imported_dataset_card", "latent_dataset_card", "model_card", "policy_usage", "raw_dataset_card",
                          "vae_card")]


@pytest.mark.slow
def test_installed_wheel_collects_and_trains_a_vae(wheel_env, tmp_path):
    bin_dir, env, _ = wheel_env
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([bin_dir / "python", "-c", "import ldt, sys; print(ldt.__file__); print(sys.path)"], work, env)
    ldt_file, path = where.stdout.splitlines()[:2]
    assert ldt_file.startswith(str(bin_dir.parent)), ldt_file  # the wheel's ldt, not the checkout's
    assert str(REPO_ROOT) not in path.replace(str(REPO_ROOT / ".venv"), ""), path

    collect = _run([bin_dir / "ldt", "collect", "--behaviour", "pursuit:skill=1", "--episodes", "2", "--max-steps", "30",
                    "--seed", "5", "--out", "raw"], work, env)
    card = (work / "raw" / "README.md").read_text()
    assert card.startswith("---\n") and "task_categories:" in card
    assert "2 episodes, 60 frames of gymnasium's `CarRacing-v3`" in card
    assert "| 0 | `pursuit:skill=1` | 2 | 60 |" in card  # the policy table, filled

    vae = _run([bin_dir / "ldt", "train-vae", "--dataset", "raw", "--out", "vae", "--preset", "tiny", "--steps", "2",
                "--threads", "1"], work, env)
    vae_card = (work / "vae" / "README.md").read_text()
    assert "library_name: ldt" in vae_card and "# VAE-GAN encoder for CarRacing (ldt)" in vae_card
    assert "holdout PSNR (dB)" in vae_card and (work / "vae" / "model.safetensors").is_file()
    for proc in (collect, vae):
        assert BANNER not in proc.stdout + proc.stderr


def test_peers_without_d3rlpy_name_the_extra(monkeypatch):
    """d3rlpy is the optional extra `ldt[peers]`: without it a peer's first use is one line naming the extra."""
    import importlib.util

    from ldt.core.errors import UsageError
    from ldt.models.registry import model_entry

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "d3rlpy" else real(name, *a))
    with pytest.raises(UsageError) as err:
        model_entry("iql")
    assert "'iql' needs d3rlpy" in str(err.value) and "ldt[peers]" in str(err.value)
    assert "\n" not in str(err.value)
