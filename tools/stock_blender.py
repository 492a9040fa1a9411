"""Virtual environments that hold only a Blender release's `bpy` wheel (and what it pulls
in: numpy, requests, zstandard, cython), as a stock Blender's Python has, for testing the
extension zip the way users run it.

    python tools/stock_blender.py 5.0.1          # prints the venv's python, creating it once

Each bpy release exists for one CPython only: 4.5 LTS and 5.0 run 3.11, 5.1 and later 3.13.
Venvs are cached under .cache/ (ignored by git); a venv is rebuilt when its stamp is missing.
"""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CACHE = os.path.join(ROOT, ".cache")
#: The Blender releases tested (tests/test_extension_install.py, `make test-matrix`) → Python.
BPY_PYTHON = {"4.5.17": "3.11", "5.0.1": "3.11", "5.2.3": "3.13", "5.3.1": "3.13"}
DEFAULT_BPY = "5.0.1"


def find_python(version: str) -> str:
    """A CPython interpreter of `version` (e.g. '3.13'): on PATH or in pyenv's versions."""
    candidates = [shutil.which(f"python{version}")]
    pyenv_root = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    candidates += sorted(glob.glob(os.path.join(pyenv_root, "versions", f"{version}.*", "bin",
                                                f"python{version}")), reverse=True)
    for exe in filter(None, candidates):
        proc = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                              capture_output=True, text=True, env=dict(os.environ, PYENV_VERSION=""))
        if proc.returncode == 0 and proc.stdout.strip() == version:
            return exe
    raise SystemExit(f"no CPython {version} found (tried PATH and {pyenv_root}/versions)")


def venv_python(bpy_version: str = DEFAULT_BPY) -> str:
    """The python of a venv with only bpy==bpy_version, created on first use."""
    if bpy_version not in BPY_PYTHON:
        raise SystemExit(f"untested bpy {bpy_version}; known: {list(BPY_PYTHON)}")
    home = os.path.join(CACHE, f"stock-bpy-{bpy_version}")
    exe = os.path.join(home, "bin", "python")
    stamp = os.path.join(home, ".installed")
    if os.path.exists(stamp) and os.path.exists(exe):
        return exe
    shutil.rmtree(home, ignore_errors=True)
    base = find_python(BPY_PYTHON[bpy_version])
    print(f"creating {home} (bpy {bpy_version}, CPython {BPY_PYTHON[bpy_version]})", file=sys.stderr, flush=True)
    subprocess.run([base, "-m", "venv", home], check=True)
    # PIP_FIND_LINKS may point at a local wheel folder: only PyPI's bpy and its own deps.
    env = dict(os.environ, PIP_FIND_LINKS="")
    subprocess.run([exe, "-m", "pip", "install", "-q", f"bpy=={bpy_version}"], check=True, env=env)
    with open(stamp, "w") as f:
        f.write(bpy_version + "\n")
    return exe


if __name__ == "__main__":
    for v in sys.argv[1:] or [DEFAULT_BPY]:
        print(venv_python(v))
