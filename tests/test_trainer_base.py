"""Issue 35 / 39: every trainer shares ldt.training.base, so each refuses the same things on --resume.

- a resume on other data (another content hash) is refused by every latent trainer, the d3rlpy peers included
  (`ldt train iql --resume` used to continue on whatever --dataset named);
- a resume asked for fewer steps than the run has done is refused, and the folder is left byte-identical
  (it used to exit 0 and record the smaller count beside the later weights).
"""

from __future__ import annotations

import pytest
from bad_inputs import tree_hash
from latent_data import pinned_latent, write_latent_dataset

from ldt.cli.main import main
from ldt.core.errors import UsageError
from ldt.training.base import check_resume_length


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    base = tmp_path_factory.mktemp("base")
    return base, pinned_latent(base, [40, 30, 50, 25])


def _other_data(base, lat):
    """The same shape and encoder as `lat`, other latents: only the content hash tells them apart."""
    import json

    meta = json.loads((lat / "meta" / "ldt.json").read_text())
    return write_latent_dataset(base / "other", [40, 30, 50, 25], dim=meta["latent_dim"], seed=9,
                                encoder=meta["encoder"])


@pytest.mark.parametrize("model_type", ["iql", "dt"])
def test_a_resume_on_other_data_is_refused_by_every_latent_trainer(pinned, tmp_path, capsys, model_type):
    base, lat = pinned
    other = _other_data(tmp_path, lat)
    out = tmp_path / model_type
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(out), "--preset", "tiny",
                 "--steps", "4"]) == 0
    before = tree_hash(out)
    capsys.readouterr()
    assert main(["train", model_type, "--dataset", str(other), "--out", str(out), "--resume", "--steps", "8"]) == 2
    err = capsys.readouterr().err
    assert "the dataset changed since the first run" in err and err.count("\n") == 1, err
    assert tree_hash(out) == before
    # the same data resumes
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(out), "--resume", "--steps", "8"]) == 0


@pytest.mark.parametrize("model_type", ["iql", "bc-mlp"])
def test_a_resume_asked_for_fewer_steps_than_done_is_refused(pinned, tmp_path, capsys, model_type):
    _, lat = pinned
    out = tmp_path / model_type
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(out), "--preset", "tiny",
                 "--steps", "6"]) == 0
    before = tree_hash(out)
    capsys.readouterr()
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(out), "--resume", "--steps", "3"]) == 2
    err = capsys.readouterr().err
    assert "has already done 6 steps, more than --steps 3" in err, err
    assert tree_hash(out) == before
    # the same length is an honest no-op that finishes the run
    assert main(["train", model_type, "--dataset", str(lat), "--out", str(out), "--resume", "--steps", "6"]) == 0


def test_check_resume_length_names_the_flag_and_allows_equal_or_longer(tmp_path):
    check_resume_length(tmp_path, 10, None)
    check_resume_length(tmp_path, 10, 10)
    check_resume_length(tmp_path, 10, 11)
    with pytest.raises(UsageError, match=r"already done 500 timesteps, more than --timesteps 100"):
        check_resume_length(tmp_path, 500, 100, "timesteps", "--timesteps")
