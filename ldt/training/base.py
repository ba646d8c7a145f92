"""What every trainer shares, so that none forgets a check the others make (docs/safety.md promises them all):

- (claiming `--out` is ldt.core.runs.claim itself: a folder this trainer did not make is refused.)
- `pin_inputs`: what the run reads, by content hash, recorded on its first start and compared on every --resume
  (another dataset or encoder would otherwise mix silently into a resumed run).
- `latent_inputs`: those inputs for a run on a latent dataset (dt, bc, reinformer, the d3rlpy peers).
- `training_episodes`: the real episodes, and the imagined ones mixed in (`ldt train --imagined`).
- `check_resume_length`: a resumed run asked to stop before the step it has already reached is refused
  (it would otherwise record the smaller count beside weights from the later step).
"""

from __future__ import annotations

from pathlib import Path

from ldt.core.errors import UsageError
from ldt.core.runs import Run


def pin_inputs(run: Run, inputs: dict[str, dict]) -> None:
    """Record `inputs` ({name: {repo_id, revision, hash}}) on a fresh run; on --resume refuse any whose hash
    differs from the first run's (ids and revisions may differ: the same content pulled by id is the same run)."""
    if run.resumed:
        run.check_inputs(**{name: {"hash": value["hash"]} for name, value in inputs.items()})
    else:
        run.record_inputs(**inputs)


def latent_inputs(episodes) -> dict[str, dict]:
    """A latent dataset's identity and its encoder's, by content."""
    from ldt.data.contracts import dataset_hash

    data_hash = dataset_hash(episodes.root)  # (a latent dataset has no videos: the same value as before them)
    encoder = dict(episodes.meta.get("encoder") or {})
    inputs = {"dataset": {**episodes.record(), "hash": data_hash},
              "encoder": {"repo_id": str(encoder.get("repo_id")), "hash": str(encoder.get("hash"))}}
    if (dreamt := getattr(episodes, "imagined_source", None)) is not None:
        inputs["imagined"] = {**{k: v for k, v in dreamt.items() if k not in ("root", "fraction")},
                              "hash": dataset_hash(dreamt["root"])}
    return inputs


def training_episodes(dataset: str, policies, top_percent, use_state: bool, imagined: dict | None):
    """What a latent trainer reads: `dataset`, real episodes only, plus `imagined` ({"repo_id", "fraction"}: an
    `ldt imagine` dataset, a share of every batch's windows ending on its dreamt frames)."""
    from ldt.core.errors import ContractError
    from ldt.data.imagined import is_imagined, require_real
    from ldt.data.windows import LatentEpisodes

    episodes = LatentEpisodes.load(dataset, policies=policies, top_percent=top_percent, use_state=use_state)
    require_real(episodes.meta, str(dataset), "`ldt train --dataset` (give it with --imagined beside real data)")
    if not imagined:
        return episodes
    if use_state:
        raise UsageError("--imagined with --use-state: a dream has no car telemetry")
    dreamt = LatentEpisodes.load(imagined["repo_id"])
    if not is_imagined(dreamt.meta):
        raise ContractError(f"--imagined {imagined['repo_id']}: not made by `ldt imagine` (its meta/ldt.json "
                            "records no world model)")
    mixed = episodes.with_imagined(dreamt, float(imagined["fraction"]))
    mixed.imagined_source["root"] = str(dreamt.root)
    return mixed


def check_resume_length(out: Path, done: int, asked: int | None, unit: str = "steps", flag: str = "--steps") -> None:
    """A resume may lengthen a run, or repeat its length (a no-op that finishes it); it may not shorten it."""
    if asked is not None and int(asked) < int(done):
        raise UsageError(f"--resume {out}: the run has already done {done} {unit}, more than {flag} {asked}; "
                         f"give {flag} {done} or more (or train a new --out)")


__all__ = ["pin_inputs", "latent_inputs", "check_resume_length"]
