"""--precision: auto picks bf16 exactly where the hardware multiplies bf16 natively; autocast follows the choice."""

from __future__ import annotations

import argparse

import pytest
import torch

from ldt.core import precision
from ldt.core.errors import UsageError
from ldt.core.precision import add_precision_argument, autocast, native_bf16, resolve_precision


def _cpuinfo_flags() -> set[str]:
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    return set()


def test_auto_on_this_cpu_follows_its_bf16_flags():
    has = bool(_cpuinfo_flags() & {"amx_bf16", "avx512_bf16"})
    assert native_bf16("cpu") is has
    assert resolve_precision("auto", "cpu") == ("bf16" if has else "fp32")


@pytest.mark.parametrize("flags, expected", [({"avx2", "fma"}, "fp32"), ({"avx2", "avx512_bf16"}, "bf16"),
                                             ({"amx_bf16", "amx_tile"}, "bf16"), (set(), "fp32")])
def test_auto_is_bf16_only_with_native_bf16_units(monkeypatch, flags, expected):
    monkeypatch.setattr(precision, "_cpu_flags", lambda: frozenset(flags))
    assert resolve_precision("auto", "cpu") == expected
    assert resolve_precision("auto", torch.device("cpu")) == expected
    # an explicit choice is always honoured
    assert resolve_precision("fp32", "cpu") == "fp32"
    assert resolve_precision("bf16", "cpu") == "bf16"


def test_cuda_without_a_gpu_resolves_to_fp32(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert native_bf16("cuda") is False
    assert resolve_precision("auto", "cuda") == "fp32"


def test_cuda_compute_capability_decides(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "current_device", lambda: 0)
    for cap, expected in (((7, 5), "fp32"), ((8, 0), "bf16"), ((9, 0), "bf16")):
        monkeypatch.setattr(torch.cuda, "get_device_capability", lambda index=None, cap=cap: cap)
        assert resolve_precision("auto", "cuda") == expected


def test_autocast_runs_matmuls_in_the_resolved_dtype():
    a, b = torch.randn(8, 16), torch.randn(16, 4)
    with autocast("bf16", "cpu"):
        assert (a @ b).dtype == torch.bfloat16
    with autocast("fp32", "cpu"):
        assert (a @ b).dtype == torch.float32
    with autocast("auto", "cpu"):
        assert (a @ b).dtype == (torch.bfloat16 if native_bf16("cpu") else torch.float32)
    # outside any context nothing changed
    assert (a @ b).dtype == torch.float32


def test_the_flag_defaults_to_auto_and_refuses_other_names():
    parser = argparse.ArgumentParser()
    add_precision_argument(parser)
    assert parser.parse_args([]).precision == "auto"
    assert parser.parse_args(["--precision", "bf16"]).precision == "bf16"
    with pytest.raises(SystemExit):
        parser.parse_args(["--precision", "fp16"])
    with pytest.raises(UsageError, match="--precision"):
        resolve_precision("fp16", "cpu")
