"""ldt.models.dt.dropout: the packed-bits keep mask (one random draw per four elements) behaves as nn.Dropout's."""

from __future__ import annotations

import math

import pytest
import torch

import ldt.models.dt.dropout as packed
import ldt.models.dt.modeling_dt as modeling_dt
from ldt.models.dt import DecisionTransformer, DTConfig
from ldt.models.dt.dropout import PackedDropout, keep_mask


@pytest.mark.parametrize("p", [0.1, 0.5, 0.03])
def test_keep_mask_drops_p_of_the_elements_and_keeps_the_mean(p):
    torch.manual_seed(0)
    n = 1_000_003  # not a multiple of 4: the last word is cut
    m = keep_mask((n,), p, torch.float32)
    p_eff = round(p * 2**15) / 2**15
    assert abs(p_eff - p) < 2**-16
    values = torch.unique(m).tolist()
    assert len(values) == 2 and values[0] == 0.0 and values[1] == pytest.approx(1 / (1 - p_eff))
    dropped = (m == 0).double().mean().item()
    assert abs(dropped - p) < 4 * math.sqrt(p * (1 - p) / n)  # within 4 standard errors of p
    assert m.double().mean().item() == pytest.approx(1.0, abs=4 * math.sqrt(p / (1 - p) / n))
    # neighbouring elements (the four halves of one draw) are independent: no pattern by position mod 4
    by_lane = (m[: n // 4 * 4].view(-1, 4) == 0).double().mean(0)
    assert (by_lane - p).abs().max().item() < 4 * math.sqrt(p * (1 - p) / (n // 4))


def test_packed_dropout_is_seeded_inert_in_eval_and_has_no_state():
    x = torch.randn(8, 30, 16)
    layer = PackedDropout(0.1)
    torch.manual_seed(3)
    a = layer(x)
    torch.manual_seed(3)
    assert torch.equal(a, layer(x)) and not torch.equal(a, layer(x))  # same seed, same mask; next draw differs
    layer.eval()
    assert layer(x) is x
    assert PackedDropout(0.0).train()(x) is x and torch.equal(PackedDropout(1.0)(x), torch.zeros_like(x))
    assert layer.state_dict() == {} and "p=0.1" in repr(layer)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        PackedDropout(1.5)
    # the gradient flows through the kept elements only, scaled as the forward
    x.requires_grad_(True)
    torch.manual_seed(4)
    y = PackedDropout(0.5).train()(x)
    y.sum().backward()
    torch.testing.assert_close(x.grad, (y.detach() / x.detach()).nan_to_num())


def test_training_attention_without_the_masks_computes_sdpas_numbers(monkeypatch):
    # with every dropout mask made the identity, the training path (attention written out, for the packed
    # mask) must give the eval path's numbers (torch's fused scaled_dot_product_attention), full and pruned
    torch.manual_seed(0)
    model = DecisionTransformer(DTConfig(state_dim=16, hidden_size=32, context=6, n_layer=2, dropout=0.1))
    b, k = 5, 6
    batch = {"states": torch.randn(b, k, 16), "actions": torch.rand(b, k, 3), "returns_to_go": torch.rand(b, k, 1),
             "timesteps": torch.arange(k).repeat(b, 1), "mask": torch.ones(b, k, dtype=torch.bool)}
    batch["mask"][0, :2] = False
    model.eval()
    with torch.no_grad():
        want, want_ref = model(batch), model.reference_forward(batch)
    identity = lambda x, p, training: x  # noqa: E731
    monkeypatch.setattr(packed, "dropout", identity)
    monkeypatch.setattr(modeling_dt, "dropout", identity)
    model.train()
    with torch.no_grad():
        torch.testing.assert_close(model(batch), want, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(model.reference_forward(batch), want_ref, rtol=1e-5, atol=1e-6)
    monkeypatch.undo()
    torch.manual_seed(1)
    assert not torch.allclose(model(batch), want)  # and the real masks do drop
