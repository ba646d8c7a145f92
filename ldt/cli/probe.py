"""`ldt probe`: linear (ridge) probes from a latent dataset's latents to what driving needs; R² on holdout episodes.

The probed quantities, per frame t (the car's state when frame t was rendered, before action t):

| quantity           | unit          | source                                                              |
|--------------------|---------------|---------------------------------------------------------------------|
| `speed`            | world units/s | `observation.state` when the dataset has it, else replay            |
| `steering_angle`   | rad           | `observation.state` when the dataset has it, else replay            |
| `angular_velocity` | rad/s         | `observation.state` when the dataset has it, else replay            |
| `lateral_offset`   | world units   | replay: signed distance from the track's centre line (+ = left)     |
| `heading_error`    | rad           | replay: car heading minus the centre line's direction, in (-π, π]   |

Replay resets the env with each episode's `seed` and steps its stored actions (CarRacing is
deterministic; every replayed reward is checked against `next.reward`). A ridge regression per
quantity is fit on the training episodes (penalty chosen by cross-validation over whole training
episodes) and scored by R² on the held-out episodes, so a probe cannot pass by memorising an episode.
A second column refits and scores the probes on the frames where the road is in view (after the
opening zoom, the car within the road's half-width): off the road the pose is often not in the frame.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


from ldt.core.argtypes import nonneg_int, open_unit, positive_int
from ldt.core.atomic import atomic_write_text
from ldt.cards.vae import PROBES_FILE, probe_table
from ldt.core.errors import ContractError, UsageError
from ldt.core.runs import claim, read_marker


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", required=True, help="latent dataset: Hub id or local folder")
    parser.add_argument("--out", type=Path, default=None, help="folder for probes.json, probes.md and the figure")
    parser.add_argument("--holdout-fraction", type=open_unit, default=0.2, help="fraction of whole episodes held out")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="draws which episodes are held out")
    parser.add_argument("--vae", default=None,
                        help="the dataset's encoder checkpoint: draws the speed-traversal figure (with --out)")
    parser.add_argument("--write-card", action="store_true",
                        help="also write probes.json into the local --vae folder; its card then shows the table")
    parser.add_argument("--max-episodes", type=positive_int, default=None, help="probe only the first N episodes")


def run(args: argparse.Namespace) -> int:
    from ldt.evaluation.probe import FIG_TRAVERSAL, probe_dataset, read, write_to_card  # numpy, lerobot
    from ldt.models.encoders import load_encoder

    if not 0.0 < args.holdout_fraction < 1.0:
        raise UsageError(f"--holdout-fraction must be in (0, 1), got {args.holdout_fraction}")
    if args.write_card and not args.vae:
        raise UsageError("--write-card needs --vae (the local checkpoint folder whose card gets the table)")
    if args.out:  # before the work: a rerun may overwrite its own probe folder, any other is refused
        mine = args.out.is_dir() and (read_marker(args.out) or {}).get("kind") == "probe"
        claim(args.out, "probe", resume=mine)
    result = probe_dataset(args.dataset, holdout_fraction=args.holdout_fraction, seed=args.seed,
                           max_episodes=args.max_episodes)
    print(probe_table(result))
    model = None
    if args.vae:
        model, _, enc_hash = load_encoder(args.vae)
        want = result["encoder"].get("hash")
        if want and want != enc_hash:
            raise ContractError(f"--vae {args.vae} (hash {enc_hash[:12]}) is not the encoder of --dataset "
                                f"{args.dataset} (hash {want[:12]})")
    if args.out:
        atomic_write_text(args.out / PROBES_FILE, json.dumps(result, indent=1) + "\n")
        atomic_write_text(args.out / "probes.md", probe_table(result) + "\n")
        if model is not None:
            from ldt.models.vae.figures import save_traversal  # lazy: matplotlib, only for --vae with --out

            lat = read(result["_root"], ["observation.latent"])["observation.latent"]
            save_traversal(model, lat, result["probes"]["speed"], args.out / FIG_TRAVERSAL, "speed")
        print(f"-> {args.out}")
    if args.write_card:
        write_to_card(Path(args.vae), result)
    return 0


# ---- the geometry of the car on the track ----------------------------------------------------

