"""What pins a study's data across sessions and machines: the latent's hash with its inputs' (the stage that
differs is named), the CPU whose kernels made it (refused before an hour of data stage elsewhere), and the CPU
the estimate's costs were measured on."""

from __future__ import annotations

import json
import os

import pytest
from latent_data import pinned_latent

from ldt.benchmark.study import find_study

STUDY_TINY = find_study("study-tiny")


def test_remade_data_that_differs_is_refused_naming_the_stage_that_differs(tmp_path):
    from ldt.benchmark.study_run import check_same_data
    from ldt.core.errors import UsageError

    latent = pinned_latent(tmp_path, [12, 10])
    out = tmp_path / "out"
    out.mkdir()
    check_same_data(out, latent)  # the first run pins the latent and its inputs
    pinned = json.loads((out / "data_hash.json").read_text())
    assert pinned["raw"] == "0" * 64 and len(pinned["encoder"]) == 64 and len(pinned["latent"]) == 64
    check_same_data(out, latent)  # the same data passes
    for changed, says in (({"encoder": "e" * 64}, "the raw dataset is the same, the VAE-GAN"),
                          ({"raw": "r" * 64}, "the raw dataset already differs"), ({}, "use another --out")):
        (out / "data_hash.json").write_text(json.dumps({**pinned, "latent": "l" * 64, **changed}))
        with pytest.raises(UsageError, match=says) as err:
            check_same_data(out, latent)
        assert "recorded cells" in str(err.value)
        if not changed:  # the same raw data and VAE-GAN (encode made other latents): no stage named
            assert "differs (" not in str(err.value) and "VAE-GAN" not in str(err.value)


def test_a_refusal_names_the_parts_of_the_raw_dataset_that_differ(tmp_path):
    from latent_data import write_latent_dataset

    from ldt.benchmark.study_run import check_same_data
    from ldt.core.errors import UsageError

    raw = write_latent_dataset(tmp_path / "raw", [9, 7])  # any LeRobotDataset stands for the raw one here
    latent = pinned_latent(tmp_path, [12, 10])
    meta_path = latent / "meta" / "ldt.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "source": {"repo_id": str(raw), "local": True, "content_hash": "0"}}))
    out = tmp_path / "out"
    out.mkdir()
    check_same_data(out, latent)
    pinned = json.loads((out / "data_hash.json").read_text())
    assert sorted(pinned["raw_parts"]) == ["data/*/*.parquet", "meta/episodes/*/*.parquet", "meta/info.json"]
    # a remake whose rows differ, its info and episode index the same
    (out / "data_hash.json").write_text(json.dumps({
        **pinned, "latent": "l" * 64, "raw": "r" * 64, "raw_parts": {**pinned["raw_parts"], "data/*/*.parquet": "x"}}))
    with pytest.raises(UsageError, match=r"the raw dataset already differs \(data/\*/\*\.parquet, or the PPO"):
        check_same_data(out, latent)


def test_a_pinned_study_refuses_to_remake_its_data_on_a_cpu_with_other_kernels(tmp_path, monkeypatch):
    import ldt.core.precision
    from ldt.benchmark.study_run import check_same_data, match_pinned_kernels
    from ldt.core.errors import UsageError

    latent = pinned_latent(tmp_path, [12, 10])
    out = tmp_path / "out"
    out.mkdir()
    match_pinned_kernels(out)  # nothing pinned yet: nothing to compare
    check_same_data(out, latent)
    pinned = json.loads((out / "data_hash.json").read_text())["cpu"]
    assert pinned == ldt.core.precision.cpu_kernels() and set(pinned["isa"]) <= set(ldt.core.precision.KERNEL_ISA)
    match_pinned_kernels(out)  # the same CPU passes
    other = {"model": "AMD EPYC", "isa": ["avx2"]} if pinned["isa"] != ["avx2"] else {"model": "X", "isa": []}
    monkeypatch.setattr(ldt.core.precision, "cpu_kernels", lambda: other)
    with pytest.raises(UsageError, match="its data was made on a CPU with .* this one has .*run it on a CPU like"):
        match_pinned_kernels(out)
    match_pinned_kernels(out, refuse=False)  # its data is made already: the cells run as they can


def test_a_cpu_with_more_instruction_sets_runs_a_study_capped_at_the_pinned_ones(tmp_path, monkeypatch, capsys):
    """Data made on an AVX2-only CPU, resumed on an AVX-512 one: the cells (which inherit this process's
    environment) run torch's kernels at AVX2; the reverse has no cap and is refused."""
    import subprocess
    import sys

    import ldt.core.precision as precision
    from ldt.benchmark.study_run import match_pinned_kernels
    from ldt.core.errors import UsageError

    caps = precision.KERNEL_CAPS["avx2"]
    for key in caps:  # set, then removed: monkeypatch undoes both, so the caps the test sets go with it
        monkeypatch.setenv(key, "")
        monkeypatch.delenv(key)
    out = tmp_path / "out"
    out.mkdir()
    (out / "data_hash.json").write_text(json.dumps({"latent": "x", "cpu": {"model": "AMD EPYC", "isa": ["avx2"]}}))
    monkeypatch.setattr(precision, "cpu_kernels",
                        lambda: {"model": "AMD EPYC", "isa": ["avx2", "avx512f", "avx512_bf16"]})
    match_pinned_kernels(out)
    assert all(os.environ[k] == v for k, v in caps.items())
    assert "its cells run capped at the first one's kernels (ATEN_CPU_CAPABILITY=avx2" in capsys.readouterr().out
    probe = "import torch; print(torch.backends.cpu.get_cpu_capability())"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True).stdout.strip() == "AVX2"  # what a cell's torch runs
    (out / "data_hash.json").write_text(json.dumps({"latent": "x", "cpu": {"model": "X", "isa": ["avx2", "avx512f"]}}))
    monkeypatch.setattr(precision, "cpu_kernels", lambda: {"model": "AMD EPYC", "isa": ["avx2"]})
    with pytest.raises(UsageError, match="no cap gives this CPU the first one's"):
        match_pinned_kernels(out)
    assert precision.kernel_caps({"isa": ["avx2", "avx512f"]}, {"isa": ["avx2", "avx512f", "amx_bf16"]}) is None
    assert precision.kernel_caps({"isa": ["avx2"]}, {"isa": ["avx2"]}) == {}


def test_bf16_asked_for_where_it_is_emulated_is_honoured_with_a_warning(monkeypatch):
    import ldt.core.precision

    monkeypatch.setattr(ldt.core.precision, "native_bf16", lambda device: False)
    with pytest.warns(RuntimeWarning, match="emulated, slower than fp32"):
        assert ldt.core.precision.resolve_precision("bf16", "cpu") == "bf16"
    assert ldt.core.precision.resolve_precision("auto", "cpu") == "fp32"


def test_auto_precision_is_fp32_under_a_kernel_cap_below_bf16_units(monkeypatch):
    """A study capped at an AVX2 CPU's kernels trains its VAE-GAN and latent policies as that CPU did: auto's
    bf16 would be emulated there (4.5 s a VAE-GAN step, against 0.5 in fp32) and give other weights."""
    import ldt.core.precision as precision

    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset({"avx2", "avx512f", "avx512_bf16"}))
    for key in ("ONEDNN_MAX_CPU_ISA", "ATEN_CPU_CAPABILITY"):
        monkeypatch.delenv(key, raising=False)
    assert precision.resolve_precision("auto", "cpu") == "bf16"
    for env, want in (({"ONEDNN_MAX_CPU_ISA": "AVX512_CORE_BF16"}, "bf16"), (precision.KERNEL_CAPS["avx2"], "fp32"),
                      ({"ONEDNN_MAX_CPU_ISA": "avx2"}, "fp32"), ({"ATEN_CPU_CAPABILITY": "avx2"}, "fp32")):
        with monkeypatch.context() as m:
            for key, value in env.items():
                m.setenv(key, value)
            assert precision.resolve_precision("auto", "cpu") == want, env


def test_the_estimate_says_when_its_costs_were_measured_on_another_kind_of_cpu(tmp_path, capsys):
    from ldt.benchmark.study_run import print_estimate
    from ldt.core.precision import cpu_kernels

    costs = {"train_cpu_s_per_update": {"dt-bf16": 0.1, "bc-bf16": 0.2, "iql-k20": 0.01},
             "eval_cpu_s_per_step": {"dt-exact": 0.002, "dt-fast": 0.001}, "data_cpu_s": 100.0}
    for cpu, noted in ((cpu_kernels(), False), ({"model": "elsewhere", "isa": ["avx2", "amx_bf16", "x"]}, True)):
        path = tmp_path / "costs.json"
        path.write_text(json.dumps({**costs, "cpu": cpu}))
        assert print_estimate(STUDY_TINY, path, "study-tiny") == 0
        printed = capsys.readouterr().out
        assert printed.startswith("study-tiny: 3 training runs") and ("was measured on a CPU with" in printed) == noted


def test_a_study_on_given_data_pins_the_kernels_it_ran_with_and_a_resume_elsewhere_matches_them(tmp_path, monkeypatch,
                                                                                                 capsys):
    """`ldt benchmark --dataset ID`: no data stage, but its cells' arithmetic is the kernels'. Started under the
    AVX2 caps on an AVX-512 CPU (to match a study run there, as paper-claim's), the pin says avx2, so a resume on
    any AVX-512 CPU caps itself alike; on a CPU that cannot, it says so and runs on."""
    import ldt.core.precision as precision
    from ldt.benchmark.study_run import check_same_data, match_pinned_kernels

    caps = precision.KERNEL_CAPS["avx2"]
    wide = {"model": "AMD EPYC", "isa": ["avx2", "avx512f", "avx512_bf16"]}
    monkeypatch.setattr(precision, "cpu_kernels", lambda: dict(wide))
    for key, value in caps.items():
        monkeypatch.setenv(key, value)
    assert precision.kernels_in_use() == {"model": "AMD EPYC", "isa": ["avx2"]}
    out = tmp_path / "out"
    out.mkdir()
    check_same_data(out, pinned_latent(tmp_path, [9, 11]))
    assert json.loads((out / "data_hash.json").read_text())["cpu"]["isa"] == ["avx2"]
    for key in caps:  # a later session on such a CPU, started without the caps
        monkeypatch.delenv(key)
    assert precision.kernels_in_use() == wide
    match_pinned_kernels(out, refuse=False)
    assert all(os.environ[k] == v for k, v in caps.items()) and "run capped" in capsys.readouterr().out
    monkeypatch.setattr(precision, "cpu_kernels", lambda: {"model": "X", "isa": []})
    match_pinned_kernels(out, refuse=False)
    assert "no cap gives it those kernels: the cells still to run compute with this CPU's" in capsys.readouterr().out
