"""armature.fileio.atomic_output: atomic, and outputs readable by others (issue 13 item 3:
the process umask decides the mode, 0644 under 022, not mkstemp's private 0600)."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from armature.fileio import atomic_output, process_umask


@pytest.fixture
def umask():
    """Set the process umask for one test, restoring it afterwards."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda m: os.umask(m)
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664),
                                            (0o077, 0o600)])
def test_output_mode_follows_the_umask(tmp_path, umask, mask, expected):
    umask(mask)
    assert process_umask() == mask
    with atomic_output(tmp_path / "a.txt") as f:
        f.write("x")
    with atomic_output(tmp_path / "b.bin", "wb") as f:
        f.write(b"x")
    assert mode(tmp_path / "a.txt") == expected and mode(tmp_path / "b.bin") == expected


def test_failure_leaves_nothing_and_keeps_the_old_file(tmp_path, umask):
    umask(0o022)
    target = tmp_path / "out.bvh"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(target) as f:
        f.write("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bvh"]
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "new.bvh") as f:
        f.write("half")
        raise RuntimeError("boom")
    assert not (tmp_path / "new.bvh").exists()


def test_reading_the_umask_never_changes_it_for_other_threads(tmp_path, umask):
    umask(0o027)
    seen, stop = set(), threading.Event()

    def watch():
        while not stop.is_set():
            seen.add(process_umask())

    t = threading.Thread(target=watch)
    t.start()
    for i in range(200):
        with atomic_output(tmp_path / f"f{i}") as f:
            f.write("x")
    stop.set()
    t.join()
    assert seen == {0o027}
