"""lerobot's own trainer on ldt's raw dataset: `lerobot-train` with ACT runs on an `ldt collect` folder."""

from __future__ import annotations

import pytest
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from ldt.cli.main import main
from ldt.data.contracts import STATE_KEY
from ldt.env.factory import TELEMETRY_NAMES

LEROBOT_TRAIN = Path(sys.executable).parent / "lerobot-train"


@pytest.mark.slow
def test_act_trains_two_steps_on_an_ldt_collect_dataset(tmp_path):
    data = tmp_path / "raw"
    assert main(["collect", "--behaviour", "pursuit:skill=1", "--behaviour", "random", "--episodes", "2",
                 "--max-steps", "16", "--seed", "4", "--out", str(data)]) == 0
    feats = json.loads((data / "meta" / "info.json").read_text())["features"]
    assert feats[STATE_KEY]["shape"] == [7] and feats[STATE_KEY]["names"] == TELEMETRY_NAMES
    # a small ACT (NOTES.md: lerobot indexes batch["observation.state"], which ldt's dataset now has);
    # no pretrained backbone (no network here), no wandb, no checkpoint
    cmd = [str(LEROBOT_TRAIN), "--dataset.repo_id=local/raw", f"--dataset.root={data}", "--policy.type=act",
           "--policy.device=cpu", "--policy.pretrained_backbone_weights=null", "--wandb.enable=false",
           "--policy.push_to_hub=false", "--save_checkpoint=false", "--steps=2", "--batch_size=2",
           "--num_workers=0", "--log_freq=1", f"--output_dir={tmp_path / 'act'}",
           "--policy.dim_model=32", "--policy.n_heads=2", "--policy.dim_feedforward=64",
           "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.use_vae=false",
           "--policy.chunk_size=4", "--policy.n_action_steps=4"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "lerobot_home"),
           "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    losses = [float(x) for x in re.findall(r"step:\d+ .*?loss:([0-9.]+)", log)]
    assert len(losses) == 2 and all(0.0 < x < 100.0 for x in losses), log[-3000:]


def test_train_lerobot_refuses_an_out_it_did_not_make_and_never_deletes_it(tmp_path, capsys):
    """Issue 39: `--out` a DT checkpoint or the dataset itself, with or without --resume, used to be deleted before
    lerobot-train started; now every such folder is refused first and left byte-identical."""
    from bad_inputs import tree_hash
    from latent_data import pinned_latent

    data = tmp_path / "raw"
    assert main(["collect", "--behaviour", "pursuit:skill=1", "--episodes", "1", "--max-steps", "12",
                 "--out", str(data)]) == 0
    lat = pinned_latent(tmp_path, [20, 20])
    dt = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(lat), "--out", str(dt), "--preset", "tiny", "--steps", "2"]) == 0
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not ldt's")
    for out in (dt, data, foreign):
        for resume in ([], ["--resume"]):
            before = tree_hash(out)
            capsys.readouterr()
            assert main(["train-lerobot", "act", "--dataset", str(data), "--out", str(out), "--steps", "2",
                         "--preset", "tiny", *resume]) == 2
            err = capsys.readouterr().err
            assert "refusing to write into it" in err and err.count("\n") == 1, err
            assert tree_hash(out) == before, (out, resume)
