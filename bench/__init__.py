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


class Baseline:
    """Another revision of the project checked out beside this one, to run side by side
    with it on the same machine in the same session: ``Baseline("4d88239")`` makes a
    detached git worktree of that revision in a temporary folder and a Python beside it
    that sees this environment's installed packages but not this tree's editable install
    (a ``.pth`` naming our site-packages; the editable finder is not loaded), so
    ``python -c "from armature.cli import main"`` run there with ``cwd=tree`` imports that
    revision's code. ``close()`` (or the ``with`` block's end) removes both.

    ``env()`` is the environment its processes need (``PYTHONPATH=tree``)."""

    def __init__(self, rev: str):
        import subprocess
        import sysconfig
        import tempfile

        self.rev = rev
        self.base = Path(tempfile.mkdtemp(prefix="armature-baseline-"))
        self.tree = self.base / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                        str(self.tree), rev], check=True)
        self.commit = subprocess.run(["git", "-C", str(self.tree), "rev-parse", "--short", "HEAD"],
                                     check=True, capture_output=True, text=True).stdout.strip()
        venv = self.base / "venv"
        base_python = Path(getattr(sys, "_base_executable", sys.executable))
        subprocess.run([str(base_python), "-m", "venv", "--without-pip", str(venv)], check=True)
        site = Path(sysconfig.get_path("purelib", vars={"base": str(venv)}))
        (site / "armature-deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
        self.python = str(venv / "bin" / "python")

    def env(self, env: dict | None = None) -> dict:
        out = dict(os.environ if env is None else env)
        out["PYTHONPATH"] = str(self.tree)
        return out

    def close(self) -> None:
        import subprocess

        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(self.tree)],
                       check=False, capture_output=True)
        shutil.rmtree(self.base, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
