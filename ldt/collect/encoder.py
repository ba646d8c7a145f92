"""The video encoder of every ldt collection: lerobot's RGB encoder config, H.264 4:4:4, with x264 held to its
kernels below AVX-512 so that a collection's videos are the same bytes on AVX2 and AVX-512 CPUs.

Why the hold: x264's AVX-512 kernels encode the same frames to other bytes than its AVX2 ones do (measured on an
AVX-512 AMD EPYC, 300 CarRacing frames at crf 10, preset medium: one digest with its own detection, another with
AVX-512 masked off, and that second one again with AVX2 masked off too), so the same plan collected on an AVX-512
CPU was not the dataset an AVX2 CPU collects, and a study pinned to its data's content hash could not resume there.
The mask goes to x264 as its `asm` option at encode time and is not written into the dataset's info: like
lerobot's encoder thread count it decides which bytes, not what format, a reader gets.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

# x264.h: X264_CPU_AVX512, "AVX-512 {F, CD, BW, DQ, VL}"
X264_CPU_AVX512 = 1 << 16

# Chosen by scripts/video_fidelity.py: H.264 4:4:4 at crf 10 keeps the 64x64 grayscale model input at
# ~49 dB (lerobot's default AV1 4:2:0 crf 30 gives ~41.5 dB there, 31.8 dB at 96x96 RGB) in fewer bytes.
VIDEO_CODEC = {"vcodec": "h264", "pix_fmt": "yuv444p", "crf": 10, "g": 2, "preset": "medium"}


def _loaded_x264() -> str | None:
    """The libx264 this process's FFmpeg encodes with, found where the loader mapped it (PyAV's wheel bundles
    its own copy under a hashed name; a system FFmpeg links the system's)."""
    try:
        with open("/proc/self/maps", encoding="ascii", errors="replace") as maps:
            for line in maps:
                path = line.split(maxsplit=5)[-1].strip()
                if "libx264" in Path(path).name:
                    return path
    except OSError:  # not Linux: no mask, x264 picks its own kernels
        pass
    return None


@functools.cache
def x264_cpu_mask() -> int | None:
    """x264's own CPU detection less AVX-512, or None where x264 cannot be asked (not loaded, no symbol)."""
    import av  # loads libavcodec, and with it libx264

    av.codec.Codec("libx264", "w")
    path = _loaded_x264()
    if path is None:
        return None
    try:
        detect = ctypes.CDLL(path).x264_cpu_detect
    except (OSError, AttributeError):
        return None
    detect.restype = ctypes.c_uint32
    return int(detect()) & ~X264_CPU_AVX512


@functools.cache
def encoder_class() -> type:
    """lerobot's RGBEncoderConfig whose codec options also hold x264 below AVX-512, made once: lerobot (seconds
    to import) loads only when a collection writes its first episode."""
    from lerobot.configs.video import RGBEncoderConfig

    class X264Encoder(RGBEncoderConfig):
        def get_codec_options(self, encoder_threads: int | None = None, as_strings: bool = False) -> dict:
            options = super().get_codec_options(encoder_threads, as_strings)
            mask = x264_cpu_mask() if self.vcodec in ("h264", "libx264") else None
            if mask is not None and "x264-params" not in options:
                options["x264-params"] = f"asm={mask}"
            return options

    X264Encoder.__qualname__ = "X264Encoder"  # pickled by name: the module's __getattr__ below finds it
    return X264Encoder


def video_encoder():
    """The encoder config every ldt collection writes its videos with."""
    return encoder_class()(**VIDEO_CODEC)


def __getattr__(name: str):
    if name == "X264Encoder":  # unpickled in a process that has not made one yet
        return encoder_class()
    raise AttributeError(name)


__all__ = ["VIDEO_CODEC", "X264_CPU_AVX512", "video_encoder", "x264_cpu_mask"]
