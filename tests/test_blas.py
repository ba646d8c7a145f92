"""numpy's BLAS runs single-threaded in ldt (see ldt/core/blas.py: a threaded SVD beside torch stalled reproduce)."""

import numpy as np
from threadpoolctl import threadpool_limits

from ldt.core.blas import blas_threads, single_threaded_blas
from ldt.cli.main import main
from ldt.models.vae.figures import fitted_gaussian_samples


def test_the_context_limits_blas_for_its_block_only():
    with threadpool_limits(limits=2, user_api="blas"):
        assert blas_threads() and set(blas_threads()) == {2}
        with single_threaded_blas():
            assert set(blas_threads()) == {1}
        assert set(blas_threads()) == {2}


def test_the_figures_svd_runs_on_one_thread_even_outside_the_cli(monkeypatch):
    # a library caller (no CLI) at 2 BLAS threads: the SVD inside multivariate_normal must still see 1
    seen = []
    real = np.linalg.svd

    def recording_svd(*args, **kwargs):
        seen.append(blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(np.linalg, "svd", recording_svd)
    with threadpool_limits(limits=2, user_api="blas"):
        z = fitted_gaussian_samples(np.random.default_rng(0).normal(size=(64, 32)), 16)
        assert set(blas_threads()) == {2}  # the caller's setting is back afterwards
    assert seen and all(set(t) == {1} for t in seen)
    assert z.shape == (16, 32) and z.dtype == np.float32 and np.isfinite(z).all()


def test_every_verb_runs_with_one_blas_thread(tmp_path, capsys):
    with threadpool_limits(limits=2, user_api="blas"):
        # a verb that fails on its input still passed the limit: it is set before the verb's own code runs
        assert main(["probe", "--dataset", str(tmp_path / "missing"), "--out", str(tmp_path / "p")]) == 2
        assert "missing" in capsys.readouterr().err
        assert set(blas_threads()) == {1}
