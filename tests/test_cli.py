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
    assert main(["collect", "--policy", "pursuit:skill=1", "--policy", "pursuit:skill=0.5", "--policy", "random",
                 "--episodes", "2", "--max-steps", "5", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "--episodes 2 with 3 policies: random get no episode" in captured.err
    assert "[2] random: 0 episodes, no episode (no return)" in captured.out and "nan" not in captured.out
    assert "| 2 | `random` | 0 | 0 | – |" in (out / "README.md").read_text()  # the card: no nan either
