"""Numeric precision of torch compute: the `--precision {auto,fp32,bf16}` flag and the autocast it selects.

bf16 is used only for compute (matmuls, convolutions under `torch.autocast`); parameters, optimiser state and
everything ldt stores (latents, returns, checkpoints) stay float32, so a bf16 run writes the same contracts.
`auto` picks bf16 only where the hardware multiplies bf16 natively (AMX / AVX512-BF16 on x86 CPUs, CUDA
compute capability >= 8.0); elsewhere bf16 is emulated and slower than float32, so `auto` means fp32 there.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import warnings
from typing import TYPE_CHECKING, ContextManager

from ldt.core.errors import UsageError

if TYPE_CHECKING:  # annotations only: the module must import without torch loaded (the CLI's --help)
    import torch

PRECISIONS = ("auto", "fp32", "bf16")
_CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def add_precision_argument(parser: argparse.ArgumentParser, default: str = "auto") -> None:
    """Add `--precision {auto,fp32,bf16}` to a verb's parser."""
    parser.add_argument(
        "--precision", choices=PRECISIONS, default=default,
        help="compute precision: bf16 autocast or float32; auto = bf16 only where the hardware has native "
             "bf16 matrix units (AMX/AVX512-BF16 CPU, CUDA compute >= 8.0). Stored outputs stay float32 "
             f"(default: {default})")


@functools.cache
def _cpu_flags() -> frozenset[str]:
    """CPU feature flags: torch's own detection (cpuinfo) first, /proc/cpuinfo as a fallback."""
    import torch  # here, not at the top: the flag's module is read by verbs' parsers that need no torch

    flags: set[str] = set()
    try:
        caps = torch.cpu.get_capabilities() if hasattr(torch.cpu, "get_capabilities") \
            else torch._C._cpu._get_cpu_capability()
        flags |= {name for name, value in caps.items() if value is True}
    except (AttributeError, RuntimeError):
        pass
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    flags |= set(line.split(":", 1)[1].split())
                    break
    except OSError:
        pass
    return frozenset(flags)


def native_bf16(device: torch.device | str) -> bool:
    """True where `device` has native bf16 matrix multiply hardware."""
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            return False
        index = device.index if device.index is not None else torch.cuda.current_device()
        return torch.cuda.get_device_capability(index) >= (8, 0)
    if device.type == "cpu":
        return not bf16_capped() and any(flag in _cpu_flags() for flag in _CPU_BF16_FLAGS)
    return False


# oneDNN's ISA names with bf16 units (its ONEDNN_MAX_CPU_ISA values; AVX10 and later all have them)
_ONEDNN_BF16_ISA = ("AVX512_CORE_BF16", "AVX512_CORE_FP16", "AVX512_CORE_AMX", "AVX10", "ALL")


def bf16_capped() -> bool:
    """True where this process's kernels are capped below bf16 units (KERNEL_CAPS): bf16 is emulated there, and
    `auto` must choose what the CPU whose kernels the cap reproduces chose, fp32 (seen: a study's VAE-GAN under
    ONEDNN_MAX_CPU_ISA=AVX2 took bf16 on an AVX-512 BF16 CPU, 4.5 s a step, and would have made other weights)."""
    onednn = os.environ.get("ONEDNN_MAX_CPU_ISA", "").upper()
    return bool(onednn) and not onednn.startswith(_ONEDNN_BF16_ISA) \
        or os.environ.get("ATEN_CPU_CAPABILITY", "").lower() in ("default", "avx2")


def resolve_precision(name: str, device: torch.device | str) -> str:
    """Map a `--precision` value to the precision actually used on `device`: "fp32" or "bf16"."""
    if name not in PRECISIONS:
        raise UsageError(f"--precision: expected one of {', '.join(PRECISIONS)}, got {name!r}")
    if name == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    if name == "bf16" and not native_bf16(device):
        # honoured (a study pins one precision for every row), but said: emulated bf16 measured ~2.8x slower than
        # fp32 for a 5,120-wide MLP on an AVX2-only CPU
        warnings.warn(f"--precision bf16 on {device} without native bf16 (AMX / AVX512-BF16 / CUDA >= 8.0): "
                      "emulated, slower than fp32 (--precision auto picks fp32 here)", RuntimeWarning, stacklevel=2)
    return name


# The instruction sets that choose torch's CPU kernels (and so how their float sums round): a dataset trained by
# torch (the PPO behaviour policy, the VAE-GAN) is remade bit for bit only on a CPU with the same ones.
KERNEL_ISA = ("avx2", "avx512f", "avx512_bf16", "amx_bf16")


def cpu_kernels() -> dict:
    """This CPU's model name and the KERNEL_ISA flags it has."""
    model = "unknown"
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    return {"model": model, "isa": [flag for flag in KERNEL_ISA if flag in _cpu_flags()]}


# What caps torch's CPU kernels at an instruction set: ATen's own (ATEN_CPU_CAPABILITY), oneDNN's convolutions
# and MKL's matmuls. Under these a CPU with more sets remakes the data a CPU with only that set made (measured
# for avx2 on an AVX-512 AMD EPYC: docs/results/README.md). Not MKL_CBWR=AVX2: MKL's reproducible branch is not the
# one MKL picks on an AVX2-only AMD CPU, and a PPO trained under it came out different.
KERNEL_CAPS = {"avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}}


def kernels_in_use() -> dict:
    """cpu_kernels(), but with the instruction sets above a KERNEL_CAPS cap left out when this process's
    environment holds that cap: what torch's kernels (and so a cell's arithmetic) use here."""
    here = cpu_kernels()
    for isa, caps in KERNEL_CAPS.items():
        if isa in here["isa"] and all(os.environ.get(k) == v for k, v in caps.items()):
            return {**here, "isa": here["isa"][:here["isa"].index(isa) + 1]}
    return here


def kernel_caps(pinned: dict, here: dict) -> dict[str, str] | None:
    """The environment under which this CPU runs the kernels of `pinned`'s: {} when they are the same already,
    None when no cap can (fewer instruction sets here, or a set whose cap is not measured)."""
    want, have = pinned.get("isa") or [], here.get("isa") or []
    if want == have:
        return {}
    if not want or not set(want) <= set(have):
        return None
    return KERNEL_CAPS.get(want[-1])  # the highest set (KERNEL_ISA's order)


def describe_cpu(cpu: dict) -> str:
    """`avx2+avx512f (Model)`: a cpu_kernels() record as the refusals and notes name it."""
    return f"{'+'.join(cpu.get('isa') or []) or 'no AVX2 / AVX-512'} ({cpu.get('model', 'unknown')})"


def autocast(precision: str, device: torch.device | str) -> ContextManager:
    """A context manager running torch compute at `precision` ("fp32", "bf16" or "auto") on `device`."""
    import torch

    device = torch.device(device)
    if resolve_precision(precision, device) == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()
