"""Issue 36: the command line reads like one tool: --version, "did you mean", every flag with its help."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from ldt.cli.main import VERBS, build_verb_parser, main
from ldt.version import __version__


def test_version_and_a_mistyped_verb(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"ldt {__version__}"
    with pytest.raises(SystemExit) as exit_:
        main(["trian"])
    assert exit_.value.code == 2
    assert "unknown verb 'trian'; did you mean 'train'?" in capsys.readouterr().err


@pytest.mark.parametrize("verb", list(VERBS))
def test_every_flag_has_help_and_shows_its_default(verb):
    parser, _ = build_verb_parser(verb)
    missing = [a.option_strings or [a.dest] for a in parser._actions if not a.help]
    assert not missing, f"ldt {verb}: flags without help: {missing}"
    text = parser.format_help()
    for action in parser._actions:
        if action.option_strings and action.help is not argparse.SUPPRESS and action.default not in (
                None, False, [], argparse.SUPPRESS) and "default" not in action.help:
            assert f"(default: {action.default})" in " ".join(text.split()), (verb, action.option_strings)


def test_the_entry_point_runs_a_verb_help():
    res = subprocess.run([sys.executable, "-m", "ldt", "eval", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "--episodes" in res.stdout and "(default: 10)" in res.stdout


def test_a_policy_given_no_episode_is_named_before_the_run_and_reported_without_nan(tmp_path, capsys):
    out = tmp_path / "raw"
    assert main(["collect", "--behaviour", "pursuit:skill=1", "--behaviour", "pursuit:skill=0.5", "--behaviour", "random",
                 "--episodes", "2", "--max-steps", "5", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "--episodes 2 with 3 policies: random get no episode" in captured.err
    assert "[2] random: 0 episodes, no episode (no return)" in captured.out and "nan" not in captured.out
    assert "| 2 | `random` | 0 | 0 | – |" in (out / "README.md").read_text()  # the card: no nan either


# the torch verbs: an unknown or absent device is argparse's one line, exit 2, before any data is read (how long it
# takes is scripts/bench_help.py's to measure, not a test's: this machine runs two test workers at once)
TORCH_VERBS = [["train", "dt", "--dataset", "nowhere", "--out", "o"], ["train-vae", "--dataset", "nowhere", "--out", "o"],
               ["encode", "--dataset", "nowhere", "--vae", "v", "--out", "o"], ["eval", "--policy", "random"],
               ["select-target", "--policy", "p", "--candidates", "1"], ["select-checkpoint", "--policy", "p"],
               ["train-world-model", "--dataset", "nowhere", "--out", "o"]]


@pytest.mark.parametrize("argv", TORCH_VERBS, ids=lambda a: a[0])
def test_device_checked_before_any_work(argv, tmp_path):
    import glob

    # this machine's absent CUDA device: the bare name where there is no GPU, an index past the last one where there is
    absent, said = (("cuda", "cuda: no CUDA device here") if not glob.glob("/dev/nvidia[0-9]*")
                    else ("cuda:99", "cuda:99: no such CUDA device here"))
    cases = [(absent, said)] + [("gpu", "unknown device 'gpu': use cpu, cuda, cuda:N or mps")] * (argv[0] == "eval")
    for device, reason in cases:
        res = subprocess.run([sys.executable, "-m", "ldt", *argv, "--device", device], capture_output=True,
                             text=True, timeout=120, cwd=tmp_path)
        err = res.stderr.strip().splitlines()
        assert res.returncode == 2 and reason in err[-1], (argv, res.stderr)
        assert not any("Traceback" in line for line in err), (argv, res.stderr)
    assert list(tmp_path.iterdir()) == []
