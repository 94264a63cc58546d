"""Where the read-only shared test data lives (``../shared/data`` or ``$ARMATURE_SHARED_DATA``)."""

import os
from pathlib import Path


def shared_data_dir() -> Path | None:
    """The shared data folder, or None when it is absent (tests then skip)."""
    env = os.environ.get("ARMATURE_SHARED_DATA")
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve().parent.parent
    candidates += [here.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]
    for c in candidates:
        if (c / "MANIFEST.md").is_file():
            return c
    return None
