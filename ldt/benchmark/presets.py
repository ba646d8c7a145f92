"""The rows and presets of `ldt benchmark`'s tables: each method's `ldt train` command and every method's budget."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Method:
    """One row: `ldt train MODEL FLAGS` (or a behaviour policy's row, added from the data)."""

    name: str
    model: str
    flags: tuple[str, ...] = ()
    batch_size: int = 64
    dataset: str = "latent"      # "latent", or "relabelled" (the QDT column's derivative dataset)
    curve: bool = False          # evaluate seed 0 at several target returns (return-conditioned models)
    select: bool = False         # choose the target return on validation seeds after training (`--select-target`)
    weight: float = 1.0          # relative cost per step, only to start long cells first
    trainer: str = "ldt"         # "ldt" (`ldt train MODEL` on the latent data) or "lerobot" (`ldt train-lerobot
                                 # MODEL`: lerobot-train on the raw frames + observation.state, `lerobot:` eval)


DT_FAMILY = dict(batch_size=64)
Q_FAMILY = dict(batch_size=256)
QDT_COLUMN = "return_to_go_qdt"

METHODS: dict[str, Method] = {m.name: m for m in [
    Method("dt", "dt", curve=True, select=True, weight=1.0, **DT_FAMILY),
    Method("dt-qdt", "dt", ("--rtg-column", QDT_COLUMN), dataset="relabelled", curve=True, select=True, weight=1.0,
           **DT_FAMILY),
    Method("reinformer", "reinformer", weight=1.1, **DT_FAMILY),
    Method("bc", "bc", weight=0.7, **DT_FAMILY),
    Method("bc-10%", "bc", ("--top-percent", "10"), weight=0.7, **DT_FAMILY),
    Method("bc-mlp", "bc-mlp", weight=0.05, **DT_FAMILY),
    Method("d3rlpy-dt", "d3rlpy-dt", weight=1.3, **DT_FAMILY),
    Method("iql", "iql", weight=0.6, **Q_FAMILY),
    Method("cql", "cql", weight=2.5, **Q_FAMILY),
    Method("td3bc", "td3bc", weight=0.5, **Q_FAMILY),
    # LeRobot's ACT on the pixels the latent methods never see (ldt.cli.train_lerobot's sizes): ~9 CPU s per batch-64
    # step on one thread (ResNet-18 on 96x96 frames + video decoding) against ~0.33 s for the DT, so ~28x; at the
    # cpu preset's budget a seed is ~5 CPU hours. Not in the presets' default rows: `--methods act` adds it
    Method("act", "act", batch_size=64, trainer="lerobot", weight=28.0),
]}
LDT_METHODS = [m for m in METHODS if METHODS[m].trainer == "ldt"]


@dataclass
class BenchPreset:
    data_preset: str                       # the `ldt reproduce` preset whose stages make the data
    seeds: int = 3
    epochs: float = 3.0                    # passes over the dataset's frames, every method alike
    train_preset: str = "cpu"              # `ldt train --preset`
    methods: list[str] = field(default_factory=lambda: list(LDT_METHODS))
    eval_episodes: int = 20
    eval_max_steps: int | None = None
    curve_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25)  # of the best return in the data
    curve_episodes: int = 10
    relabel_flags: tuple[str, ...] = ()
    # `--select-target` candidates, as fractions of the best return in the data, and episodes per candidate
    select_fractions: tuple[float, ...] = (0.8, 1.0, 1.2, 1.4)
    val_episodes: int = 5
    val_max_steps: int | None = None


CPU_METHODS = [m for m in LDT_METHODS if m != "d3rlpy-dt"]
PRESETS: dict[str, BenchPreset] = {
    "tiny": BenchPreset(data_preset="tiny", seeds=2, epochs=0.5, train_preset="tiny", eval_episodes=2,
                        eval_max_steps=40, curve_fractions=(0.5, 1.0), curve_episodes=1,
                        relabel_flags=("--value-steps", "20"), select_fractions=(0.5, 1.0), val_episodes=1,
                        val_max_steps=40),
    # sized for <= 3 h wall on 2 cores (estimate from measured per-step costs: ldt.cli.benchmark's README
    # section); d3rlpy's DT (1.24x ldt's DT per step) is left out of the default rows to fit, `--methods` adds it
    "cpu": BenchPreset(data_preset="cpu", seeds=3, epochs=2.0, methods=CPU_METHODS),
    "cpu-best": BenchPreset(data_preset="cpu-best", seeds=3, epochs=2.0, methods=CPU_METHODS),
}


def method_steps(method: Method, preset: BenchPreset, frames: int) -> int:
    """The same sample budget for every method: `epochs` passes over the frames at the method's batch size."""
    return max(1, math.ceil(preset.epochs * frames / method.batch_size))


__all__ = ["Method", "BenchPreset", "METHODS", "PRESETS", "LDT_METHODS", "CPU_METHODS", "QDT_COLUMN", "method_steps"]
