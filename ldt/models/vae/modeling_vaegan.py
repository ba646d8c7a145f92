"""The VAE-GAN: conv encoder / decoder with a diagonal-Gaussian latent, and a PatchGAN discriminator."""

from __future__ import annotations

import numpy as np
import torch
from huggingface_hub import PyTorchModelHubMixin
from torch import nn

from ldt.env.factory import ObsTransform
from ldt.models.vae.configuration_vaegan import VAEGANConfig


def _norm(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(8, c), c)


class ResBlock(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(_norm(c), nn.SiLU(), nn.Conv2d(c, c, 3, padding=1),
                                  _norm(c), nn.SiLU(), nn.Conv2d(c, c, 3, padding=1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class Encoder(nn.Module):
    """(B, C, S, S) in [-1, 1] -> mean and log-variance, each (B, c, S / 2**n, S / 2**n)."""

    def __init__(self, cfg: VAEGANConfig):
        super().__init__()
        layers: list[nn.Module] = []
        prev = cfg.obs_transform.channels
        for c in cfg.channels:
            layers += [nn.Conv2d(prev, c, 4, stride=2, padding=1), _norm(c), nn.SiLU()]  # halves H, W
            layers += [ResBlock(c) for _ in range(cfg.res_blocks)]
            prev = c
        layers += [nn.Conv2d(prev, 2 * cfg.latent_channels, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, logvar = self.net(x).chunk(2, dim=1)  # 2 x (B, c, h, w)
        return mean, logvar.clamp(-30.0, 20.0)


class Decoder(nn.Module):
    """z (B, c, h, w) -> reconstruction (B, C, S, S) on the [-1, 1] scale (linear output, as in LDM)."""

    def __init__(self, cfg: VAEGANConfig):
        super().__init__()
        chans = list(reversed(cfg.channels))
        layers: list[nn.Module] = [nn.Conv2d(cfg.latent_channels, chans[0], 3, padding=1)]
        layers += [ResBlock(chans[0]) for _ in range(cfg.res_blocks)]
        for i, c in enumerate(chans):
            out = chans[i + 1] if i + 1 < len(chans) else chans[-1]
            layers += [nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(c, out, 3, padding=1),  # doubles H, W
                       _norm(out), nn.SiLU()]
            if i + 1 < len(chans):  # no residual blocks at full resolution: it is the costliest stage
                layers += [ResBlock(out) for _ in range(cfg.res_blocks)]
        self.net = nn.Sequential(*layers)
        self.conv_out = nn.Conv2d(chans[-1], cfg.obs_transform.channels, 3, padding=1)

    @property
    def last_layer(self) -> torch.Tensor:
        """Weight the adaptive adversarial weight takes grad norms at (LDM's `get_last_layer`)."""
        return self.conv_out.weight

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.conv_out(self.net(z))


class PatchDiscriminator(nn.Module):
    """PatchGAN (pix2pix NLayerDiscriminator): one real/fake logit per image patch, plus its features."""

    def __init__(self, cfg: VAEGANConfig):
        super().__init__()
        blocks: list[nn.Module] = []
        prev, c = cfg.obs_transform.channels, cfg.disc_channels
        for i in range(cfg.disc_layers):
            stride = 2 if i < cfg.disc_layers - 1 else 1
            norm = nn.Identity() if i == 0 else _norm(c)
            blocks.append(nn.Sequential(nn.Conv2d(prev, c, 4, stride=stride, padding=1), norm, nn.LeakyReLU(0.2)))
            prev, c = c, min(c * 2, cfg.disc_channels * 8)
        self.blocks = nn.ModuleList(blocks)
        self.head = nn.Conv2d(prev, 1, 4, stride=1, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        feats = []
        for block in self.blocks:
            x = block(x)
            feats.append(x)
        return self.head(x), feats  # logits (B, 1, p, p)


class VAEGAN(nn.Module, PyTorchModelHubMixin, library_name="ldt", tags=["vae-gan", "carracing"],
             repo_url="https://github.com/ldt/ldt"):
    """VAE-GAN of the seed paper (Sec. 4.2): encode frames to flat latents, decode latents, sample the prior."""

    def __init__(self, config: VAEGANConfig | dict | None = None):
        super().__init__()
        if config is None:
            config = VAEGANConfig()
        elif isinstance(config, dict):
            known = VAEGANConfig.__dataclass_fields__
            config = VAEGANConfig(**{k: v for k, v in config.items() if k in known})
        self.config = config
        self._hub_mixin_config = config  # config.json is always the normalised dataclass
        self.encoder = Encoder(config)
        self.decoder = Decoder(config)
        self.discriminator = PatchDiscriminator(config)

    # --- contract used by encode / eval / DT ---
    @property
    def transform(self) -> ObsTransform:
        return self.config.obs_transform

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        c, h, w = self.config.latent_shape
        return (c, h, w)

    @staticmethod
    def to_input(obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Transformed frames (N, S, S, C) uint8 -> (N, C, S, S) float in [-1, 1]."""
        x = torch.as_tensor(obs)
        return x.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)  # (N, C, S, S)

    @staticmethod
    def to_uint8(x: torch.Tensor) -> np.ndarray:
        """(N, C, S, S) on [-1, 1] -> (N, S, S, C) uint8."""
        x = ((x.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
        return x.permute(0, 2, 3, 1).cpu().numpy()  # (N, S, S, C)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.decoder(z)

    def forward(self, x: torch.Tensor, sample: bool = True):
        mean, logvar = self.encode(x)
        z = mean + torch.randn_like(mean) * torch.exp(0.5 * logvar) if sample else mean
        return self.decode(z), mean, logvar

    def _device(self) -> torch.device:
        return next(self.parameters()).device

    @torch.no_grad()
    def encode_transformed(self, obs: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Transformed frames (N, S, S, C) uint8 -> posterior means (N, D) float32, flattened as (c, h, w)."""
        was_training = self.training
        if was_training:  # .eval() walks every submodule: ~3% of a lockstep eval step when called each step
            self.eval()
        out = []
        for i in range(0, len(obs), batch_size):
            mean, _ = self.encode(self.to_input(obs[i:i + batch_size]).to(self._device()))
            out.append(mean.flatten(1).float().cpu().numpy())  # (B, c*h*w)
        if was_training:
            self.train()
        if not out:
            return np.zeros((0, self.latent_dim), np.float32)
        return np.concatenate(out).astype(np.float32, copy=False)

    @torch.no_grad()
    def encode_frames(self, frames: np.ndarray, batch_size: int = 256) -> np.ndarray:
        """Raw env frames (N, 96, 96, 3) uint8 -> posterior means (N, D) float32 (transform applied here)."""
        frames = np.asarray(frames)
        if frames.ndim == 3:
            frames = frames[None]
        if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
            raise ValueError(f"encode_frames expects (N, H, W, 3) uint8 frames, got {frames.shape} {frames.dtype}")
        return self.encode_transformed(self.transform(frames), batch_size=batch_size)

    @torch.no_grad()
    def decode_latents(self, latents: np.ndarray | torch.Tensor) -> np.ndarray:
        """Flat latents (N, D) -> decoded frames (N, S, S, C) uint8."""
        z = torch.as_tensor(np.asarray(latents, dtype=np.float32)).to(self._device())
        z = z.reshape(-1, *self.latent_shape)  # (N, c, h, w)
        return self.to_uint8(self.decode(z))

    @torch.no_grad()
    def sample_prior(self, n: int, generator: torch.Generator | None = None) -> np.ndarray:
        """n samples z ~ N(0, I) decoded to frames (N, S, S, C) uint8 (the paper's Fig. 5)."""
        z = torch.randn(n, *self.latent_shape, generator=generator)
        return self.decode_latents(z.flatten(1))
