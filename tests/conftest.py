import os
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# every test app would start the live path's builder processes; the live tests start them
# on their first stream (as a service with ARMATURE_LIVE_WARM=0 does)
os.environ.setdefault("ARMATURE_LIVE_WARM", "0")

from armature.shared_data import shared_data_dir  # noqa: E402


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The ../shared/data folder; skips the test cleanly when it is absent."""
    d = shared_data_dir()
    if d is None:
        pytest.skip("shared data folder (../shared/data or $ARMATURE_SHARED_DATA) is absent")
    return d
