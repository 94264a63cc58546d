"""Benchmarks, run by hand (``.venv/bin/python bench/<name>.py``); each prints its figures."""

from __future__ import annotations

import compileall
import os
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def cached_bytecode() -> str:
    """Compile the product's modules to bytecode (``__pycache__``), as a user's Python does
    on the first run of a command and reuses on every later one. Benches that time whole
    commands call this first: an environment with ``PYTHONDONTWRITEBYTECODE`` set (this
    machine's shell) never caches it, and each process then compiles ~0.2-0.4 s of source
    before doing anything. Returns a line saying what was done, for the bench's header."""
    ok = all(compileall.compile_dir(str(ROOT / pkg), quiet=1)
             for pkg in ("armature", "app", "workers", "api_schemas") if (ROOT / pkg).is_dir())
    flag = os.environ.get("PYTHONDONTWRITEBYTECODE")
    return (f"bytecode cached ({'ok' if ok else 'some modules failed to compile'}"
            f"{'; PYTHONDONTWRITEBYTECODE is set here' if flag else ''})")


def armature_command() -> list[str]:
    """The installed ``armature`` command beside this Python (the venv's), else on PATH:
    benches that time or score whole commands run it as a user does."""
    exe = Path(sys.executable).with_name("armature")
    return [str(exe)] if exe.exists() else [shutil.which("armature") or "armature"]
