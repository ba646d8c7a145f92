"""Issue 36 (item 7): quiet by default, clear at the end — third-party chatter off unless `-v`, progress bars as
plain lines off a terminal, and a trainer's last line naming its checkpoint and TensorBoard folder."""

from __future__ import annotations

import io

import pytest
from clirun import ldt

from ldt.cli.main import main
from ldt.core.progress import progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_off_a_terminal_writes_whole_lines_and_on_one_redraws(monkeypatch):
    monkeypatch.setenv("LDT_PROGRESS_SECONDS", "0")
    log = io.StringIO()
    for _ in progress_bar(range(5), desc="train dt", unit="step", file=log):
        pass
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert all(line.startswith("train dt:") for line in lines), lines
    assert "5/5" in lines[-1] and len(lines) >= 2  # the start, every update (0 s apart here) and the end
    # a bar whose postfix changes every step (as collect's and train's do) still writes at most one line a period
    monkeypatch.setenv("LDT_PROGRESS_SECONDS", "3600")
    log = io.StringIO()
    bar = progress_bar(total=100, desc="collect", file=log)
    for i in range(100):
        bar.set_postfix({"return": i})
        bar.update(1)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) <= 3 and "100/100" in lines[-1] and "return=99" in lines[-1], lines
    term = _Terminal()
    for _ in progress_bar(range(5), desc="train dt", file=term):
        pass
    assert "\r" in term.getvalue()  # tqdm's own bar, redrawn in place


@pytest.mark.slow
def test_collect_is_quiet_off_a_terminal_and_v_brings_lerobot_back(tmp_path, tiny_chain):
    raw = tmp_path / "raw"
    run = ldt("collect", "--behaviour", "random", "--episodes", "2", "--max-steps", "20", "--workers", "2",
              "--out", raw, env={"LDT_PROGRESS_SECONDS": "0"})
    assert "\r" not in run.stderr
    for chatter in ("Auto-inserting", "moov atom", "Svt[info]", "Processing data files"):
        assert chatter not in run.stderr, (chatter, run.stderr[-2000:])
    assert any(line.startswith("collect: 100%") and "2/2" in line for line in run.stderr.splitlines()), run.stderr
    assert f"{raw}: 2 episodes, 40 frames" in run.stdout
    quiet = ldt("split", tiny_chain.raw, "--out", tmp_path / "quiet", "--split", "a=0", "--split", "b=1")
    loud = ldt("split", tiny_chain.raw, "--out", tmp_path / "loud", "--split", "a=0", "--split", "b=1", "-v")
    assert "Processing data files" not in quiet.stderr and "Processing data files" in loud.stderr
    assert quiet.stdout == loud.stdout.replace("loud", "quiet")


def test_train_ends_naming_its_checkpoint_and_tensorboard_logs(tmp_path, tiny_chain, capsys):
    out = tmp_path / "dt"
    assert main(["train", "dt", "--dataset", str(tiny_chain.latent), "--out", str(out), "--preset", "tiny",
                 "--steps", "2"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert f"checkpoint {out}, TensorBoard logs {out / 'logs'}" in last
    assert any((out / "logs").rglob("events.out.tfevents.*"))
