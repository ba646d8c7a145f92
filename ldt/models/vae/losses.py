"""VAE-GAN objective: reconstruction + disc-feature perceptual + KL, and a PatchGAN adversarial loss with
LDM's discriminator warm-up and adaptive weight (grad-norm ratio at the decoder's last layer)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ldt.env.factory import bar_rows
from ldt.models.vae.configuration_vaegan import VAEGANConfig
from ldt.models.vae.modeling_vaegan import VAEGAN


def kl_divergence(mean: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(q(z|x) || N(0, I)) summed over z, per sample: (N,)."""
    return 0.5 * (mean.pow(2) + logvar.exp() - 1.0 - logvar).flatten(1).sum(1)


def reconstruction_loss(x: torch.Tensor, xrec: torch.Tensor, kind: str, bar_weight: float = 1.0) -> torch.Tensor:
    """Per-pixel L1 / L2 on (N, C, H, W); with bar_weight != 1 a weighted mean in which the indicator bar's rows
    count bar_weight times (the speed bar is 1-3 px tall at 64x64: unweighted it is a rounding error of the loss)."""
    err = (x - xrec).abs() if kind == "l1" else (x - xrec).pow(2)
    if bar_weight == 1.0:
        return err.mean()
    h = x.shape[-2]
    w = torch.ones(h, 1, dtype=err.dtype, device=err.device)
    w[h - bar_rows(h):] = bar_weight
    return (err * w).mean() / w.mean()  # still a mean per pixel: the losses' balance is unchanged elsewhere


def feature_loss(real_feats: list[torch.Tensor], fake_feats: list[torch.Tensor]) -> torch.Tensor:
    """Larsen et al.'s learned similarity: L1 between discriminator features of x and its reconstruction."""
    return sum((r.detach() - f).abs().mean() for r, f in zip(real_feats, fake_feats)) / len(real_feats)


def generator_adv_loss(logits_fake: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "hinge":
        return -logits_fake.mean()
    return F.binary_cross_entropy_with_logits(logits_fake, torch.ones_like(logits_fake))


def discriminator_loss(logits_real: torch.Tensor, logits_fake: torch.Tensor, kind: str) -> torch.Tensor:
    if kind == "hinge":
        return 0.5 * (F.relu(1.0 - logits_real).mean() + F.relu(1.0 + logits_fake).mean())
    return 0.5 * (F.binary_cross_entropy_with_logits(logits_real, torch.ones_like(logits_real))
                  + F.binary_cross_entropy_with_logits(logits_fake, torch.zeros_like(logits_fake)))


def adaptive_weight(nll: torch.Tensor, g_loss: torch.Tensor, last_layer: torch.Tensor,
                    cfg: VAEGANConfig) -> torch.Tensor:
    """LDM: balance the adversarial gradient against the reconstruction gradient at the decoder output."""
    nll_grad = torch.autograd.grad(nll, last_layer, retain_graph=True)[0]
    g_grad = torch.autograd.grad(g_loss, last_layer, retain_graph=True)[0]
    w = nll_grad.norm() / (g_grad.norm() + 1e-4)
    return w.clamp(0.0, cfg.max_adaptive_weight).detach() * cfg.disc_weight


class LPIPSLoss(torch.nn.Module):
    """Optional LPIPS: only from a local state dict, because its backbone weights cannot be downloaded here."""

    def __init__(self, weights_path: str):
        super().__init__()
        try:
            import lpips  # noqa: F401  (optional; not a dependency of ldt)
        except ImportError as err:
            raise ValueError("perceptual='lpips' needs the optional `lpips` package installed") from err
        import lpips

        self.net = lpips.LPIPS(net="vgg", pretrained=False, pnet_rand=True, verbose=False)
        self.net.load_state_dict(torch.load(weights_path, map_location="cpu", weights_only=True), strict=False)
        self.net.requires_grad_(False).eval()

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if x.shape[1] == 1:  # LPIPS nets take RGB
            x, y = x.expand(-1, 3, -1, -1), y.expand(-1, 3, -1, -1)
        return self.net(x, y).mean()


class VAEGANLoss:
    """Computes both players' losses for one batch; returns the losses and the numbers worth logging."""

    def __init__(self, cfg: VAEGANConfig):
        self.cfg = cfg
        self.lpips = LPIPSLoss(cfg.lpips_weights) if cfg.perceptual == "lpips" else None
        if cfg.perceptual == "lpips" and not cfg.lpips_weights:
            raise ValueError("perceptual='lpips' needs lpips_weights: a local path to the LPIPS weights")

    def generator(self, model: VAEGAN, x: torch.Tensor, step: int) -> tuple[torch.Tensor, torch.Tensor, dict]:
        cfg = self.cfg
        xrec, mean, logvar = model(x)
        rec = reconstruction_loss(x, xrec, cfg.rec_loss, cfg.bar_weight)
        adversarial_on = cfg.adversarial and step >= cfg.disc_start
        need_disc = cfg.perceptual == "disc" or adversarial_on
        logits_fake = None
        perc = torch.zeros((), device=x.device)
        if need_disc:
            logits_fake, fake_feats = model.discriminator(xrec)
        if cfg.perceptual == "disc":
            with torch.no_grad():
                _, real_feats = model.discriminator(x)
            perc = feature_loss(real_feats, fake_feats)
        elif cfg.perceptual == "lpips":
            perc = self.lpips(x, xrec)
        nll = rec + cfg.perceptual_weight * perc
        kl = kl_divergence(mean, logvar).mean() / x[0].numel()  # per pixel, as LDM's sum-over-pixels NLL
        loss = nll + cfg.kl_weight * kl
        logs = {"loss/rec": rec.item(), "loss/perceptual": perc.item(), "loss/kl": kl.item()}
        if adversarial_on:
            g_loss = generator_adv_loss(logits_fake, cfg.disc_loss)
            d_weight = adaptive_weight(nll, g_loss, model.decoder.last_layer, cfg)
            loss = loss + d_weight * g_loss
            logs.update({"loss/g_adv": g_loss.item(), "loss/d_weight": d_weight.item()})
        logs["loss/total"] = loss.item()
        return loss, xrec.detach(), logs

    def discriminator(self, model: VAEGAN, x: torch.Tensor, xrec: torch.Tensor) -> tuple[torch.Tensor, dict]:
        logits_real, _ = model.discriminator(x)
        logits_fake, _ = model.discriminator(xrec.detach())
        d_loss = discriminator_loss(logits_real, logits_fake, self.cfg.disc_loss)
        return d_loss, {"loss/disc": d_loss.item(), "disc/logits_real": logits_real.mean().item(),
                        "disc/logits_fake": logits_fake.mean().item()}
