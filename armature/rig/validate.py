"""Run the Khronos glTF validator (npm ``gltf-validator``) on a GLB, offline, through Node.

The validator is a JavaScript library without a command line (NOTES.md); this feeds it the
file's bytes on stdin with a short inline ES module. The npm packages come from the
project's ``package.json`` (``make node-deps``), looked up in ``$ARMATURE_NODE_MODULES`` or
the repository's ``node_modules``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

_SCRIPT = r"""
import { createRequire } from 'module';
const require = createRequire(process.env.ARMATURE_NODE_MODULES + '/');
const validator = require('gltf-validator');
const chunks = [];
for await (const c of process.stdin) chunks.push(c);
const bytes = new Uint8Array(Buffer.concat(chunks));
const report = await validator.validateBytes(bytes, { maxIssues: 200 });
process.stdout.write(JSON.stringify(report));
"""


def node_modules_dir() -> Path | None:
    """The folder holding the npm packages, or None when they are not installed."""
    env = os.environ.get("ARMATURE_NODE_MODULES")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "node_modules")
    for c in candidates:
        if (c / "gltf-validator").is_dir():
            return c
    return None


def validator_available() -> bool:
    return shutil.which("node") is not None and node_modules_dir() is not None


def validate_glb(data: bytes | str | os.PathLike, timeout: float = 120.0) -> dict:
    """The validator's JSON report for GLB bytes or a file path.

    ``report["issues"]`` has ``numErrors``, ``numWarnings``, ``numInfos``, ``numHints`` and
    ``messages`` (each with ``code``, ``message``, ``severity`` 0=error … 3=hint, ``pointer``).
    Raises RuntimeError when node or the validator package is missing.
    """
    if not isinstance(data, (bytes, bytearray)):
        data = Path(data).read_bytes()
    nm = node_modules_dir()
    node = shutil.which("node")
    if nm is None or node is None:
        raise RuntimeError("gltf-validator is not installed (run `make node-deps`)")
    env = dict(os.environ, ARMATURE_NODE_MODULES=str(nm))
    proc = subprocess.run([node, "--input-type=module", "-e", _SCRIPT], input=bytes(data),
                          capture_output=True, timeout=timeout, env=env, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"gltf-validator failed: {proc.stderr.decode(errors='replace')[-400:]}")
    return json.loads(proc.stdout)
