"""Hyperparameters of the VAE-GAN (model, losses, training) in one dataclass, and the size presets."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

from ldt.env.factory import ObsTransform
from ldt.core.errors import ConfigError


@dataclass
class VAEGANConfig:
    """Every knob of the VAE-GAN; `config.json` of a checkpoint is this dataclass as JSON."""

    model_type: str = "vaegan"
    # "vaegan": the adversarial phase runs from disc_start; "ae": the same network and losses without it (the
    # discriminator is never trained, so the perceptual term sees its fixed random features): the ablation
    variant: str = "vaegan"
    # observation transform the model sees (ObsTransform.to_dict()); 64x64 grayscale as in the paper
    transform: dict = field(default_factory=lambda: ObsTransform().to_dict())

    # --- architecture: z has shape (latent_channels, size / 2**num_down, size / 2**num_down) ---
    channels: tuple[int, ...] = (32, 64, 128)  # encoder width after each stride-2 conv (num_down = len)
    res_blocks: int = 1  # residual blocks at each resolution
    latent_channels: int = 4  # 8x8x4 = 256: spatial latents reconstruct far better than a 1x1 bottleneck
    disc_channels: int = 32  # PatchGAN width
    disc_layers: int = 3  # PatchGAN depth: 3 layers -> 70x70-style receptive field, here ~ 22 px patches

    # --- losses (LDM's LPIPSWithDiscriminator, with Larsen's disc-feature loss as the perceptual term) ---
    rec_loss: str = "l1"  # "l1" | "l2", per-pixel mean on [-1, 1]
    # weight of the indicator bar's rows (bottom eighth: speed, ABS, steering, gyro) in that mean; 1 = plain mean
    bar_weight: float = 1.0
    kl_weight: float = 1e-4  # on KL summed over z / number of pixels (LDM's normalisation)
    perceptual: str = "disc"  # "disc" (Larsen et al.), "lpips" (local weights only), "none"
    perceptual_weight: float = 0.1
    lpips_weights: str | None = None  # path to a local LPIPS state dict when perceptual == "lpips"
    disc_loss: str = "hinge"  # "hinge" | "bce"
    # The adaptive weight (LDM) is the grad-norm ratio |d nll| / |d g_adv| at the decoder's last layer, times
    # disc_weight. It rises as the discriminator's gradient fades, and the rise feeds itself: measured on the
    # cpu preset (scripts in issue 15's report), with LDM's 0.5 and cap 1e4 it grew 10x (0.1-0.4 -> 1.7-2.6)
    # within 150 adversarial steps, the runaway behind the README's 6.1 and the reconstructions' collapse.
    # 0.1 and a cap of 2 on the ratio bound the adversarial push at 0.2x the reconstruction gradient there;
    # the first 50 adversarial steps then cost no holdout PSNR (30.42 dB against 29.43 dB with 0.5).
    disc_weight: float = 0.1
    disc_start: int = 2000  # steps of pure autoencoder training before the adversarial terms switch on
    max_adaptive_weight: float = 2.0  # cap on the ratio, before disc_weight

    # --- optimisation ---
    lr: float = 4.5e-4
    disc_lr: float = 4.5e-4
    betas: tuple[float, float] = (0.5, 0.9)
    batch_size: int = 64
    steps: int = 20000
    holdout_fraction: float = 0.1  # of episodes, whole episodes held out for PSNR / SSIM
    eval_every: int = 1000
    eval_frames: int = 1024  # holdout frames (evenly spaced) scored at each eval; 4x that at the end
    save_every: int = 1000
    # the checkpoint kept at the top level is the best holdout evaluation so far (every eval_every steps and
    # at disc_start, the AE phase's end), not the last step: a bad adversarial stretch cannot cost the run
    select_metric: str = "psnr"
    log_every: int = 50
    seed: int = 0
    split_seed: int | None = None  # draws the holdout episodes (None: `seed`); fixed across a seed band
    max_train_frames: int | None = None  # cap on cached training frames (evenly strided), for memory

    # --- provenance (filled by train-vae) ---
    dataset: dict | None = None  # {"repo_id", "revision"} of the training data
    latent_shape: list[int] | None = None  # [c, h, w]; derived, written for consumers of config.json

    def __post_init__(self):
        self.channels = tuple(int(c) for c in self.channels)
        self.betas = tuple(float(b) for b in self.betas)
        size = int(self.transform["size"])
        down = 2 ** len(self.channels)
        if size % down:
            raise ConfigError(f"transform size {size} is not divisible by 2**{len(self.channels)}")
        shape = [int(self.latent_channels), size // down, size // down]
        if self.latent_shape is not None and list(self.latent_shape) != shape:
            raise ConfigError(f"config latent_shape {self.latent_shape} disagrees with the architecture {shape}")
        self.latent_shape = shape
        for name, allowed in (("rec_loss", ("l1", "l2")), ("perceptual", ("disc", "lpips", "none")),
                              ("disc_loss", ("hinge", "bce")), ("variant", ("vaegan", "ae")),
                              ("select_metric", ("psnr", "ssim"))):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not self.bar_weight > 0:
            raise ConfigError(f"bar_weight must be > 0, got {self.bar_weight}")

    @property
    def adversarial(self) -> bool:
        return self.variant == "vaegan"

    @property
    def obs_transform(self) -> ObsTransform:
        return ObsTransform.from_dict(self.transform)

    @property
    def latent_dim(self) -> int:
        c, h, w = self.latent_shape
        return c * h * w

    def with_overrides(self, **overrides) -> "VAEGANConfig":
        known = {f.name for f in fields(self)}
        bad = set(overrides) - known
        if bad:
            raise ConfigError(f"unknown VAEGANConfig field(s): {sorted(bad)}")
        return replace(self, latent_shape=None, **overrides)


# Presets change numbers only. `cpu`: the reference run on 2 cores (one torch thread: 0.67 s/step in
# the AE phase, 1.35 s/step adversarial, measured). On 50 mixed full episodes (45k training frames) it
# took 15:52 wall on a shared machine and scored 29.9 dB / SSIM 0.923 on 5 held-out episodes (32.8 dB
# at step 600, before the adversarial phase starts: the first GAN steps cost PSNR; that run used
# disc_weight 0.5 and no cap, and kept its last step, not its best evaluation).
# `paper`: the paper's batch 64, trained for a day on a GPU.
PRESETS: dict[str, dict] = {
    "tiny": {"channels": (8, 16, 32), "res_blocks": 0, "disc_channels": 8, "disc_layers": 2, "batch_size": 8,
             "steps": 40, "disc_start": 20, "eval_every": 20, "save_every": 20, "log_every": 5, "eval_frames": 64},
    "cpu": {"channels": (16, 32, 64), "res_blocks": 1, "disc_channels": 32, "batch_size": 32,
            "steps": 900, "disc_start": 600, "eval_every": 150, "save_every": 150},
    "paper": {"channels": (64, 128, 256), "res_blocks": 2, "disc_channels": 64, "batch_size": 64,
              "steps": 200000, "disc_start": 50000, "eval_every": 5000, "save_every": 5000},
}


def preset_config(name: str, **overrides) -> VAEGANConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown VAE preset {name!r}; choose from {', '.join(PRESETS)}")
    return VAEGANConfig().with_overrides(**{**PRESETS[name], **overrides})
