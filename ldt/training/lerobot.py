"""LeRobot policies trained by lerobot-train on an ldt raw dataset: the command, log-spaced snapshots."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ldt.core.errors import DataError
from ldt.core.runs import MARKER, claim, read_marker, write_marker
from ldt.training.snapshots import copy_snapshot, snapshot_path, snapshot_steps

# Sizes per preset. ACT's defaults (dim 512, 4 encoder layers, chunk 100) are for 50 Hz arms on a GPU; `cpu` halves
# the transformer (dim 256, 2 encoder layers) and predicts 20-step chunks, executing 10 before re-planning (0.2 s
# of driving). Its ResNet-18, trained from scratch (ImageNet weights would be a download), is most of the cost:
# ~8.3 CPU s per batch-64 step on one thread in float32 (bf16 autocast was slower on this CPU).
PRESETS: dict[str, dict[str, dict[str, str]]] = {
    "act": {
        "tiny": {"dim_model": "32", "n_heads": "2", "dim_feedforward": "64", "n_encoder_layers": "1",
                 "n_decoder_layers": "1", "use_vae": "false", "chunk_size": "4", "n_action_steps": "4"},
        "cpu": {"dim_model": "256", "n_heads": "8", "dim_feedforward": "1024", "n_encoder_layers": "2",
                "n_decoder_layers": "1", "use_vae": "true", "chunk_size": "20", "n_action_steps": "10"},
    },
}
CHECKPOINT = Path("checkpoints") / "last" / "pretrained_model"


def lerobot_train_command(policy: str, dataset: Path, out: Path, steps: int, batch_size: int, seed: int,
                          preset: str, extra: list[str], snapshots: int = 0) -> list[str]:
    """The `lerobot-train` argv (fresh run): the dataset as a local LeRobotDataset, the preset's policy sizes."""
    sizes = [f"--policy.{k}={v}" for k, v in PRESETS[policy][preset].items()]
    # every snapshot step must be a saving step: their gcd (steps/2^(N-1) when 2^(N-1) divides steps)
    save_freq = math.gcd(*snapshot_steps(steps, snapshots)) if snapshots else max(1, steps // 4)
    return [str(Path(sys.executable).parent / "lerobot-train"), f"--dataset.repo_id=local/{dataset.name}",
            f"--dataset.root={dataset}", f"--policy.type={policy}", "--policy.device=cpu",
            "--policy.pretrained_backbone_weights=null", "--policy.push_to_hub=false", "--wandb.enable=false",
            *sizes, f"--steps={steps}", f"--batch_size={batch_size}", f"--seed={seed}", "--num_workers=0",
            f"--save_freq={save_freq}", "--env_eval_freq=0", f"--log_freq={max(1, min(200, steps // 10))}",
            f"--output_dir={out}", *extra]


def take_snapshots(out: Path, steps: int, n: int) -> None:
    """OUT/snapshots/step-*: the pretrained_model of each log-spaced checkpoint lerobot-train saved."""
    from lerobot.common.train_utils import get_step_checkpoint_dir

    for step in snapshot_steps(steps, n):
        src = get_step_checkpoint_dir(out, steps, step) / CHECKPOINT.parts[-1]
        if snapshot_path(out, step).is_dir():  # taken before a kill (its checkpoint may be pruned since)
            continue
        if not (src / "config.json").is_file():
            raise DataError(f"{src}: lerobot-train saved no checkpoint at step {step} (expected with "
                            f"--snapshots {n}); train it again with --snapshots")
        copy_snapshot(src, out, step)
    # the snapshots hold the policies; only the last checkpoint's training state is needed again (--resume)
    last = (out / "checkpoints" / "last").resolve()
    for folder in (out / "checkpoints").iterdir():
        if folder.is_dir() and not folder.is_symlink() and folder.resolve() != last:
            shutil.rmtree(folder)
    print(f"[train-lerobot] snapshots at steps {snapshot_steps(steps, n)}: {out / 'snapshots'}")


KIND = "train-lerobot"


def _has_checkpoint(out: Path) -> bool:
    return (out / CHECKPOINT / "train_config.json").is_file()


def claim_lerobot_out(out: Path, resume: bool) -> bool:
    """ldt's --out rule for a folder lerobot-train writes: one ldt did not make, or made for another kind (a DT
    checkpoint, a dataset), is refused before anything in it is touched. True: resume from its last checkpoint.

    lerobot-train refuses an existing folder on a fresh run, so an own folder holding no checkpoint (killed before
    its first save) is removed, and the marker is written once lerobot-train has made the folder again."""
    run = claim(out, KIND, resume, resumable=_has_checkpoint, legacy=lambda d: (d / "checkpoints").is_dir(),
                create=False)
    if not run.resumed and out.is_dir():
        shutil.rmtree(out)  # ours (claim checked the marker) and without a checkpoint: nothing to lose
    return run.resumed


def run_lerobot_train(cmd: list[str], out: Path, threads: int | None) -> None:
    """Run lerobot-train, marking `out` as this verb's as soon as lerobot-train has created it."""
    env = dict(os.environ)
    if threads:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    print("$ " + " ".join(cmd), flush=True)
    proc = subprocess.Popen(cmd, env=env)
    while proc.poll() is None:
        if out.is_dir() and not (out / MARKER).exists():
            write_marker(out, KIND)
        time.sleep(0.2)
    if out.is_dir() and read_marker(out) is None:
        write_marker(out, KIND)
    if proc.returncode != 0:
        raise DataError(f"lerobot-train exited {proc.returncode}; its log is above (the command is its first line)")
    if not (out / CHECKPOINT / "model.safetensors").is_file():
        raise DataError(f"lerobot-train finished but wrote no {out / CHECKPOINT}")
