"""The generic CSV reader's fast path (numpy loadtxt, vectorized grouping) against its
row-by-row path: identical recordings on generated files, identical errors on bad ones."""

from __future__ import annotations

import numpy as np
import pytest

from armature.errors import InputFormatError
from armature.kinect import readers
from armature.kinect.joints import KINECT_V2, KINECT_V2_PARENT

FIELDS = ("positions", "confidence", "timestamps", "parents", "body_ids", "frame_index")


def _slow(path, text):
    keep = readers._generic_rows_fast
    readers._generic_rows_fast = lambda *a: None
    try:
        return readers.read_generic_csv(path, text)
    finally:
        readers._generic_rows_fast = keep


def _same(a, b):
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert np.array_equal(x, y, equal_nan=True), k
        # signed zeros and NaN positions too
        assert np.array_equal(np.signbit(x), np.signbit(y)), k
    assert a.joint_names == b.joint_names and a.source_joint_names == b.source_joint_names
    assert a.nominal_fps == b.nominal_fps and a.format == b.format


WRITER_COLUMNS = ["frame", "time", "body", "joint", "parent", "x", "y", "z", "confidence"]


def _generated(rng, nan_words: bool, cols: list[str] | None = None) -> str:
    """A generic CSV with random column order (unless ``cols``), optional columns, several
    bodies, joints missing from some frames, shuffled rows, empty / NaN / word confidences."""
    if cols is None:
        cols = ["frame", "joint", "x", "y", "z"]
        for opt in ("time", "body", "parent", "confidence"):
            if rng.random() < 0.7:
                cols.append(opt)
        rng.shuffle(cols)
    names = list(KINECT_V2[: rng.integers(3, 26)])
    if rng.random() < 0.3:  # names padded with spaces: stripped by both paths
        names = [f" {n} " if i % 3 == 0 else n for i, n in enumerate(names)]
    bodies = [0] if rng.random() < 0.5 else [0, 7, 2**52 + 1]
    F = int(rng.integers(1, 40))
    rows = []
    for f in range(F):
        for b in bodies:
            if len(bodies) > 1 and rng.random() < 0.2:
                continue  # a body absent from a frame
            for n in names:
                if rng.random() < 0.1:
                    continue  # a joint missing from this frame
                c = {"frame": [str(f), f"{f}.0", f"{f}.4"][rng.integers(3)],
                     "time": "" if rng.random() < 0.05 else f"{f / 30 + rng.normal(0, 1e-3):.6f}",
                     "body": str(b) if b or rng.random() < 0.7 else "",
                     "joint": n, "parent": KINECT_V2_PARENT.get(n.strip()) or ""}
                xyz = rng.normal(0, 1000, 3)
                r = rng.random()
                if r < 0.08:
                    c.update(x="", y="", z="")
                elif r < 0.12 and nan_words:
                    c.update(x="nan", y=f"{xyz[1]:.3f}", z="NaN")
                elif r < 0.14:
                    c.update(x="-0", y="0", z=f"{xyz[2]:.17g}")
                else:
                    c.update(x=f"{xyz[0]:.4f}", y=f" {xyz[1]:.5e}", z=f"{xyz[2]:.3f} ")
                words = ["1", "0", "0.25", "0.7", "", "1.0"]
                if nan_words:
                    words += ["tracked", " Inferred", "missing", "nan"]
                c["confidence"] = words[rng.integers(len(words))]
                rows.append(",".join(c[k] for k in cols))
    rng.shuffle(rows)
    if rng.random() < 0.3:
        rows.insert(int(rng.integers(len(rows) + 1)), "")
    meta = ["# units: mm", "# up: +z", "# fps: 30"] if rng.random() < 0.5 else ["# fps: 25"]
    return "\n".join([*meta, ",".join(cols), *rows]) + "\n"


@pytest.mark.parametrize("seed", range(60))
def test_fast_equals_row_by_row_on_generated_files(tmp_path, seed):
    rng = np.random.default_rng(seed)
    text = _generated(rng, nan_words=seed % 2 == 1, cols=WRITER_COLUMNS if seed % 3 == 0 else None)
    path = tmp_path / "g.csv"
    path.write_text(text)
    try:
        slow = _slow(path, text)
    except InputFormatError as e:
        with pytest.raises(InputFormatError) as fast_err:
            readers.read_generic_csv(path, text)
        assert str(fast_err.value) == str(e)
        return
    _same(readers.read_generic_csv(path, text), slow)


def test_fast_path_is_taken_on_plain_files():
    """Files as Armature's writer writes them (empty coordinates for missing joints, empty
    parent of the root, several bodies, shuffled rows) do not fall back to the slow path."""
    for seed in range(10):
        text = _generated(np.random.default_rng(seed), nan_words=False, cols=WRITER_COLUMNS)
        lines = text.splitlines()
        start = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
        header = [h.strip().lower() for h in lines[start].split(",")]
        col = {h: i for i, h in enumerate(header)}
        assert readers._generic_rows_fast(text, lines, start, header, col) is not None, seed


@pytest.mark.parametrize("row, slow_only", [
    ('0,Hips,"1",2,3', True),            # quoted field
    ("0,Hips,1,2", True),                # short row
    ("0,Hips,abc,2,3", True),            # not a number
    ("0,Hips,1_0,2,3", True),            # Python float() reads it, loadtxt does not
    ("0.5,Hips,1,2,3 # note", True),     # '#' inside a row
    ("inf,Hips,1,2,3", True),            # frame not finite
    ("0,Hips,1,2,3,extra", False),       # longer rows are fine in both
    ("0," + "J" * 40 + ",1,2,3", True),  # name longer than the fast field
])
def test_odd_rows_give_the_slow_paths_result(tmp_path, row, slow_only):
    text = "# fps: 30\nframe,joint,x,y,z\n0,Spine,0,1,0\n" + row + "\n"
    path = tmp_path / "o.csv"
    path.write_text(text)
    lines = text.splitlines()
    fast_rows = readers._generic_rows_fast(text, lines, 1, ["frame", "joint", "x", "y", "z"],
                                           {"frame": 0, "joint": 1, "x": 2, "y": 3, "z": 4})
    assert (fast_rows is None) == slow_only
    try:
        slow = _slow(path, text)
    except InputFormatError as e:
        with pytest.raises(InputFormatError) as err:
            readers.read_generic_csv(path, text)
        assert str(err.value) == str(e)
        return
    _same(readers.read_generic_csv(path, text), slow)


def test_bad_cell_names_file_and_line(tmp_path):
    text = "# fps: 30\nframe,joint,x,y,z\n0,Hips,0,1,0\n\n1,Hips,0,x1,0\n"
    path = tmp_path / "b.csv"
    path.write_text(text)
    with pytest.raises(InputFormatError, match=r"b\.csv: line 5: malformed row '1,Hips,0,x1,0'"):
        readers.read_generic_csv(path, text)
