"""`--device` for every torch verb: checked when the command line is parsed, before any data is read.

`cpu`, `cuda`, `cuda:N` or `mps`; left out, a verb uses cuda where torch sees one, else cpu. An unknown name or a
device this machine does not have is argparse's one line (exit 2) in well under a second: where no NVIDIA device
node exists, CUDA is refused without importing torch (a few seconds on a loaded machine).
"""

from __future__ import annotations

import argparse
import glob
import re
import sys

_NAME = re.compile(r"^(cpu|mps|cuda(:\d+)?)$")


def device_type(text: str) -> str:
    """argparse `type=` for --device."""
    name = text.strip().lower()
    if not _NAME.match(name):
        raise argparse.ArgumentTypeError(f"unknown device {text!r}: use cpu, cuda, cuda:N or mps")
    if name.startswith("cuda"):
        if not glob.glob("/dev/nvidia[0-9]*") and sys.platform.startswith("linux"):
            raise argparse.ArgumentTypeError(f"{name}: no CUDA device here (no /dev/nvidia*; torch would see none)")
        import torch

        count = torch.cuda.device_count()
        index = int(name.partition(":")[2] or 0)
        if index >= count:
            raise argparse.ArgumentTypeError(f"{name}: no such CUDA device here (torch sees {count})")
    if name == "mps":
        import torch

        if not torch.backends.mps.is_available():
            raise argparse.ArgumentTypeError("mps: not available here (torch sees no Apple GPU)")
    return name


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", type=device_type, default=None,
                        help="torch device: cpu, cuda, cuda:N or mps (default: cuda where available, else cpu)")


def default_device(device: str | None) -> str:
    """The device a verb runs on: the one given, else cuda where torch sees one, else cpu."""
    if device:
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


__all__ = ["device_type", "add_device_argument", "default_device"]
