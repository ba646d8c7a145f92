"""Running ldt from the tests, one way each: in-process (`cli`), as a subprocess (`ldt`), stopped mid-save
(`start_hung`), and a measurement script loaded as a module (`load_script`)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

from ldt.cli.main import main

REPO = Path(__file__).resolve().parent.parent
SCRIPTS = REPO / "scripts"


def cli(capsys, *argv) -> tuple[int, str]:
    """Run `ldt ARGV` in-process: (exit code, the one stderr line saying "error:", or "").

    Progress bars share stderr, so the message is the one line that says "error:"; a traceback or a second
    error line fails the test."""
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) <= 1, lines
    return rc, (lines[-1].strip() if lines else "")


def ldt(*args, check: bool = True, env: dict | None = None, cwd: Path | None = None,
        timeout: float = 300) -> subprocess.CompletedProcess:
    """`python -m ldt ARGS` in a subprocess, offline; with `check`, a non-zero exit fails with its stderr."""
    out = subprocess.run([sys.executable, "-m", "ldt", *map(str, args)], capture_output=True, text=True,
                         timeout=timeout, cwd=cwd, env={**os.environ, "HF_HUB_OFFLINE": "1", **(env or {})})
    if check:
        assert out.returncode == 0, out.stderr[-3000:]
    return out


def start_hung(argv: list, signal_file: Path, n: int = 1) -> subprocess.Popen:
    """Start real `ldt ARGV` with its n-th torch.save hanging half-written (tests/bad_inputs.py); return once
    it hangs there (the caller kills it, or lets it hold its --out)."""
    proc = subprocess.Popen([sys.executable, str(REPO / "tests" / "bad_inputs.py"), "--hang-at-save", str(n),
                             "--signal", str(signal_file), "--", *map(str, argv)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not signal_file.exists():
        assert proc.poll() is None, f"ldt ended before its save {n}: {proc.stderr.read()[-2000:]}"
        assert time.time() < deadline
        time.sleep(0.1)
    return proc


def load_script(name: str):
    """scripts/NAME.py as a module, to test its own arithmetic without running it."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
