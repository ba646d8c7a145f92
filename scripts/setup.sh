#!/usr/bin/env bash
# Sets up ldt on a fresh machine: Python 3.12 (lerobot 0.6.1 needs it), FFmpeg's shared libraries
# (torchcodec decodes video with them), and a venv at .venv with the exact versions of requirements.lock.
set -euo pipefail
cd "$(dirname "$0")/.."

find_python312() {
  for p in "${PYTHON312:-}" "$(command -v python3.12 || true)" \
           "$(ls -d "$(pyenv root 2>/dev/null || echo /root/.pyenv)"/versions/3.12*/bin/python 2>/dev/null | sort -V | tail -n 1)"; do
    if [ -n "$p" ] && [ -x "$p" ] && "$p" -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
      echo "$p"; return 0
    fi
  done
  return 1
}

if ! PY=$(find_python312); then
  if command -v pyenv >/dev/null; then
    echo "setup: installing Python 3.12 with pyenv" >&2
    pyenv install -s 3.12
    PY=$(find_python312)
  else
    echo "setup: Python 3.12 not found and pyenv missing; install python3.12 or set PYTHON312=/path/to/python3.12" >&2
    exit 1
  fi
fi

# FFmpeg shared libraries for torchcodec (without them lerobot falls back to pyav, slower)
if ! ldconfig -p 2>/dev/null | grep -q 'libavutil.so.5[6-9]\|libavutil.so.60'; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    echo "setup: installing FFmpeg shared libraries (apt)" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ffmpeg >/dev/null
  else
    echo "setup: FFmpeg shared libraries not found; video decoding falls back to pyav" >&2
  fi
fi

if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2>/dev/null; then
  rm -rf .venv
  "$PY" -m venv .venv
fi
# the lock holds every package at an exact version (torch 2.11 from PyPI: lerobot 0.6.1 needs < 2.12);
# requirements-nodeps.lock (d3rlpy, whose gymnasium==1.0.0 pin is for online helpers ldt does not use)
# goes in a second step without its dependencies, which are all pinned in requirements.lock
LOCKS=(requirements.lock requirements-nodeps.lock requirements-ray.lock)
if ! cat "${LOCKS[@]}" | cmp -s - .venv/.ldt-lock 2>/dev/null; then
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -r requirements.lock
  .venv/bin/pip install -q --no-deps -r requirements-nodeps.lock
  .venv/bin/pip install -q -r requirements-ray.lock  # ldt[ray], for tests/test_engine_ray.py
  cat "${LOCKS[@]}" > .venv/.ldt-lock
fi
.venv/bin/pip install -q --no-deps -e . 2>/dev/null || .venv/bin/pip install --no-deps -e .
# the LeRobot env plugin (`--env.type=ldt_carracing` in lerobot-train / lerobot-eval): a second, optional
# distribution; lerobot imports it by its `lerobot_env_` name, ldt never imports it
.venv/bin/pip install -q --no-deps -e plugins/lerobot_env_ldt 2>/dev/null || .venv/bin/pip install --no-deps -e plugins/lerobot_env_ldt
echo "setup: ready (.venv/bin/ldt)" >&2
