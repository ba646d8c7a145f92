"""`ldt encode`: a raw dataset through the VAE-GAN encoder into the latent derivative dataset of docs/datasets.md."""

from __future__ import annotations

import argparse
from pathlib import Path


from ldt.core.devices import add_device_argument
from ldt.core.argtypes import positive_int
from ldt.data.contracts import (ContractError)
from ldt.engine import add_engine_arguments, engine_options
from ldt.core.errors import UsageError
from ldt.core.precision import add_precision_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, help="raw dataset: Hub id or local folder")
    parser.add_argument("--vae", required=True, help="VAE-GAN checkpoint: Hub id or local folder")
    parser.add_argument("--out", required=True, type=Path, help="latent dataset folder to write (must not exist)")
    parser.add_argument("--batch-size", type=positive_int, default=256, help="frames per encoder forward pass")
    parser.add_argument("--repo-id", default=None,
                        help="repo id recorded in the new dataset (default: local/<out name>)")
    add_device_argument(parser)
    parser.add_argument("--threads", type=positive_int, default=None,
                        help="torch CPU threads (1 avoids OpenMP thrashing on a shared, loaded machine)")
    # auto (bf16 on AMX / AVX512-BF16): the cpu-preset encoder at 1.15-1.21x the frames/s of fp32 here at load
    # ~5 (scripts/bench_vae.py; 0.80x at load ~14), and the same precision `ldt eval` encodes with online
    add_precision_argument(parser)
    add_engine_arguments(parser, workers=True)  # episode-range shards as datatrove tasks (ldt.encode.shards)


def run(args: argparse.Namespace) -> int:
    from ldt.encode.dataset import encode_dataset  # torch, lerobot: not for `ldt encode --help`

    import torch  # lazy: `ldt encode --help` stays fast

    threads = torch.get_num_threads()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        info = encode_dataset(args.dataset, args.vae, args.out, batch_size=args.batch_size,
                              repo_id=args.repo_id, device=args.device, precision=args.precision,
                              engine=engine_options(args))
    except (ContractError, FileNotFoundError, FileExistsError) as err:
        raise UsageError(str(err)) from None
    finally:
        torch.set_num_threads(threads)
    if info.get("submitted"):
        return 0
    print(f"encoded {info['frames']} frames of {info['episodes']} episodes to D={info['latent_dim']} latents "
          f"in {info['seconds']:.1f} s ({info['frames'] / max(info['seconds'], 1e-9):.0f} frames/s) -> {args.out}")
    return 0


