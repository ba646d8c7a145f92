"""ldt's videos are the bytes x264 makes below AVX-512, whatever the CPU (ldt/collect/encoder.py says why)."""

from __future__ import annotations

import json

import pytest

from ldt.collect import encoder, recording
from ldt.collect.encoder import VIDEO_CODEC, X264_CPU_AVX512, video_encoder, x264_cpu_mask

X264_CPU_AVX2 = 1 << 15  # x264.h


def test_the_encoders_options_hold_x264_below_avx512():
    mask = x264_cpu_mask()
    assert mask is not None, "libx264 not found in this process: ldt's videos would depend on the CPU"
    assert mask & X264_CPU_AVX512 == 0
    if " avx2 " in open("/proc/cpuinfo").read():
        assert mask & X264_CPU_AVX2  # the hold keeps every kernel below AVX-512
    options = video_encoder().get_codec_options(None, as_strings=True)
    assert options["x264-params"] == f"asm={mask}"
    assert {k: options[k] for k in ("crf", "g", "preset")} == {"crf": "10", "g": "2", "preset": "medium"}


def _video_bytes(root) -> bytes:
    (video,) = (root / "videos").rglob("*.mp4")
    return video.read_bytes()


@pytest.fixture(scope="module")
def episode():
    from ldt.env.factory import make_env
    from ldt.policies import make_policy

    return recording.run_episode(make_env(max_episode_steps=120), make_policy("pursuit:skill=0.7"), 11)


def test_a_collected_video_is_the_one_an_older_cpu_makes(tmp_path, episode, monkeypatch):
    """Written by `ldt collect`'s own writer: the same bytes as the same frames encoded by x264 held to its
    pre-AVX2 kernels, so a CPU with AVX2 only, or with AVX-512 too, collects the same dataset."""
    from lerobot.configs.video import RGBEncoderConfig

    recording.write_episode_dataset(tmp_path / "ldt", episode, 11, 0)
    older = x264_cpu_mask() & ~X264_CPU_AVX2
    monkeypatch.setattr(recording, "video_encoder", lambda: RGBEncoderConfig(
        **VIDEO_CODEC, extra_options={"x264-params": f"asm={older}"}))
    recording.write_episode_dataset(tmp_path / "older", episode, 11, 0)
    ours, theirs = _video_bytes(tmp_path / "ldt"), _video_bytes(tmp_path / "older")
    assert len(ours) > 10_000 and ours == theirs
    # the hold is not part of the dataset's format: its info names lerobot's fields only, as before it
    info = json.loads((tmp_path / "ldt" / "meta" / "info.json").read_text())
    assert info["features"]["observation.image"]["info"]["video.extra_options"] == {}


def test_an_encoder_unpickles_in_a_fresh_process():
    import pickle
    import subprocess
    import sys

    blob = pickle.dumps(video_encoder())
    code = "import pickle, sys; e = pickle.loads(sys.stdin.buffer.read()); print(type(e).__name__, e.crf)"
    out = subprocess.run([sys.executable, "-c", code], input=blob, capture_output=True, check=True)
    assert out.stdout.decode().split() == ["X264Encoder", "10"]
    assert encoder.X264Encoder is type(video_encoder())
