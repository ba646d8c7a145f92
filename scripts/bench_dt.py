"""Training samples/s of ldt's Decision Transformer vs transformers' DecisionTransformerModel, one run.

Same size (hidden 128, 3 layers, 1 head, K=20, D=256, batch 64 by default), same loss (masked
MSE on actions), same optimizer (AdamW + grad clip). Variants, each adding one change, so the
table shows what each bought:

  hf            transformers.DecisionTransformerModel (predicts state, action, return; GPT-2 blocks)
  ldt-plain     ldt's DT computed the plain way (`reference_forward`): no unused state/return
                heads, no position table, fused QKV matmul, F.scaled_dot_product_attention
                (is_causal=True) instead of a padding-mask attention
  ldt           + only the work the loss reads (`forward`): tokens after the last state token
                dropped, the last block computed at the state tokens only (same numbers)
  ldt-compiled  + torch.compile

Each variant runs in float32 and under bf16 autocast (`ldt.core.precision`, what `--precision bf16` does;
weights and optimizer stay float32), side by side. Steps are interleaved one at a time (hf/fp32,
hf/bf16, ldt-plain/fp32, ...), so load from other processes on a shared machine hits all variants
alike; each variant's median step (and best, least disturbed, step) is reported as samples/s and as
the ratio to hf at the same precision.

    python scripts/bench_dt.py [--batch-size 64] [--steps 30] [--threads N] [--precisions fp32,bf16]
                               [--no-compile] [--json F]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F


def make_batch(b: int, k: int, d: int, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(b, k, dtype=torch.bool)
    mask[: b // 8, : k // 2] = False  # some left-padded windows, as at episode starts
    return {"states": torch.randn(b, k, d, generator=g), "actions": torch.rand(b, k, 3, generator=g),
            "returns_to_go": torch.rand(b, k, 1, generator=g) * 900,
            "timesteps": torch.randint(0, 1000, (b, k), generator=g), "mask": mask}


def hf_variant(args):
    from transformers import DecisionTransformerConfig, DecisionTransformerModel

    cfg = DecisionTransformerConfig(state_dim=args.state_dim, act_dim=3, hidden_size=args.hidden, n_layer=args.layers,
                                    n_head=1, n_inner=4 * args.hidden, activation_function="gelu", max_ep_len=1024,
                                    action_tanh=True, resid_pdrop=0.1, embd_pdrop=0.1, attn_pdrop=0.1)
    model = DecisionTransformerModel(cfg)

    def loss_fn(batch):
        _, action_preds, _ = model(states=batch["states"], actions=batch["actions"],
                                   returns_to_go=batch["returns_to_go"] / 1000.0, timesteps=batch["timesteps"],
                                   attention_mask=batch["mask"].long(), return_dict=False)
        m = batch["mask"]
        return F.mse_loss(action_preds[m], batch["actions"][m])

    return model, loss_fn


def ldt_variant(args, mode: str):
    from ldt.models.dt import DecisionTransformer, DTConfig

    model = DecisionTransformer(DTConfig(state_dim=args.state_dim, hidden_size=args.hidden, n_layer=args.layers,
                                         n_head=1, context=args.context, dropout=0.1))
    fwd = {"plain": model.reference_forward, "pruned": model,
           "compiled": torch.compile(model) if mode == "compiled" else None}[mode]

    def loss_fn(batch):
        return model.head.loss(fwd(batch), batch["actions"], batch["mask"])

    return model, loss_fn


def timed_step(model, loss_fn, batch, precision: str) -> float:
    """Seconds for one full training step (forward under `precision`'s autocast, backward, clip, AdamW)."""
    from ldt.core.precision import autocast

    opt = model._bench_opt
    t0 = time.perf_counter()
    with autocast(precision, "cpu"):
        loss = loss_fn(batch)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
    opt.step()
    return time.perf_counter() - t0


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--context", type=int, default=20)
    p.add_argument("--state-dim", type=int, default=256)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--steps", type=int, default=30, help="timed training steps per variant and precision")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--precisions", default="fp32,bf16", help="comma-separated: fp32, bf16 (autocast)")
    p.add_argument("--no-compile", action="store_true")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    from ldt.core.precision import resolve_precision

    if args.threads:
        torch.set_num_threads(args.threads)
    precisions = [x for x in args.precisions.split(",") if x]
    torch.manual_seed(0)
    batch = make_batch(args.batch_size, args.context, args.state_dim)
    variants = {"hf": hf_variant(args), "ldt-plain": ldt_variant(args, "plain"), "ldt": ldt_variant(args, "pruned")}
    if not args.no_compile:
        variants["ldt-compiled"] = ldt_variant(args, "compiled")
    params = {}
    for name, (model, loss_fn) in variants.items():
        model.train()
        model._bench_opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)
        params[name] = sum(p.numel() for p in model.parameters())
        t0 = time.perf_counter()
        for prec in precisions:
            for _ in range(3):  # warm-up (and compilation for the compiled variant)
                timed_step(model, loss_fn, batch, prec)
        print(f"{name}: {params[name]:,} parameters, warm-up {time.perf_counter() - t0:.1f} s", flush=True)
    runs = [(name, prec) for name in variants for prec in precisions]
    times = {run: [] for run in runs}
    for i in range(args.steps):
        for name, prec in runs:  # interleaved: load from other processes hits every variant alike
            model, loss_fn = variants[name]
            times[(name, prec)].append(timed_step(model, loss_fn, batch, prec))
        if (i + 1) % 10 == 0:
            print(f"step {i + 1}/{args.steps}: " + ", ".join(f"{n}/{q} {args.batch_size / v[-1]:.0f}"
                                                          for (n, q), v in times.items()), flush=True)
    b = args.batch_size
    best = {run: b / min(v) for run, v in times.items()}
    med = {run: b / statistics.median(v) for run, v in times.items()}
    print(f"\nDT training step, batch {b}, K={args.context}, D={args.state_dim}, hidden {args.hidden}, "
          f"{args.layers} layers, {torch.get_num_threads()} thread(s), {args.steps} interleaved steps per variant "
          f"and precision; median samples/s (best step in brackets); ldt's default precision here "
          f"(--precision auto) = {resolve_precision('auto', 'cpu')}")
    head = "| variant | params | " + " | ".join(f"{q} samples/s | {q} × hf" for q in precisions)
    if "fp32" in precisions and "bf16" in precisions:
        head += " | bf16 / fp32"
    print(head + " |")
    print("|" + "---|" * head.count("|"))
    for n in variants:
        row = f"| {n} | {params[n]:,} | "
        row += " | ".join(f"{med[(n, q)]:.0f} ({best[(n, q)]:.0f}) | {med[(n, q)] / med[('hf', q)]:.2f}×"
                          for q in precisions)
        if "fp32" in precisions and "bf16" in precisions:
            row += f" | {med[(n, 'bf16')] / med[(n, 'fp32')]:.2f}×"
        print(row + " |")
    auto = resolve_precision("auto", "cpu")
    if "fp32" in precisions and auto in precisions:
        print(f"ldt's default ({auto}) vs hf's default (fp32): {med[('ldt', auto)] / med[('hf', 'fp32')]:.2f}× "
              f"(median), {best[('ldt', auto)] / best[('hf', 'fp32')]:.2f}× (best)")
    key = lambda run: f"{run[0]}/{run[1]}"  # noqa: E731
    result = {"config": vars(args), "threads": torch.get_num_threads(), "params": params,
              "best_samples_per_s": {key(r): v for r, v in best.items()},
              "median_samples_per_s": {key(r): v for r, v in med.items()},
              "step_seconds": {key(r): v for r, v in times.items()},
              "median_speedup_vs_hf_same_precision": {key(r): med[r] / med[("hf", r[1])] for r in med},
              "best_speedup_vs_hf_same_precision": {key(r): best[r] / best[("hf", r[1])] for r in best}}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
