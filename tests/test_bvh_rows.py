"""The MOTION row formatters (armature.bvh.rows) against the reference %-formatting and the
previous numpy formatter (``digit_rows``, the writer's formatter up to issue 26), on
tricky values, random values and the channel values of every real take and BVH."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armature.bvh import channel_values, read_bvh
from armature.bvh import rows as R


def _all_agree(v: np.ndarray) -> bytes:
    """The text of ``v`` with 6 decimals; asserts every formatter that takes it agrees."""
    ref = R.percent_rows(v, 6)
    fast = R.table_rows(v)
    if fast is not None:
        assert fast == ref
    old = R.digit_rows(v, 6)
    if old is not None:
        assert old == ref
    assert R.format_rows(v, 6) == ref
    return ref


def test_negative_zero_and_tiny_negatives_print_without_sign():
    v = np.array([[-0.0, -1e-12, -4.9e-7, -5e-7, -1e-300, 0.0]])
    assert R.table_rows(v) == b"0.000000 " * 5 + b"0.000000\n"
    assert _all_agree(v) == R.table_rows(v)
    # just past the half: the sign stays
    assert _all_agree(np.array([[-5.1e-7]])) == b"-0.000001\n"


def test_rounding_ties_go_to_even_like_numpy_round():
    # (n + 0.5) / 1e6 for many n: wherever v * 1e6 lands exactly on the half, rint takes
    # the even neighbour, as np.round (and so the reference) does
    n = np.arange(-50_000, 50_000)
    v = ((n + 0.5) / 1e6).reshape(-1, 10)
    text = _all_agree(v)
    assert R.table_rows(v) is not None
    exact = (n + 0.5) / 1e6 * 1e6 == n + 0.5
    assert exact.sum() > 1000  # the test does meet real ties
    # and binary-exact halves of the last digit: 0.0000125 is not, 2.5 * 2**-20 is
    w = np.array([[2.5 * 2.0**-20, 0.125, 1.5e-6, 2.5e-6, 0.9999995, 1.0000005]])
    _all_agree(w)
    assert text.count(b"\n") == len(v)


def test_integer_part_widths_and_the_slot_limit():
    v = np.array([[0.5, 7.0, 42.25, 100.0, 999.999999, 1000.0, 1001.5, 12345.678901,
                   999999.9999994, -999999.9999994, -1000.000001, 10.0]])
    text = _all_agree(v)
    assert text.split()[8:10] == [b"999999.999999", b"-999999.999999"]
    # rounds to a 7-digit integer part: the table declines, the others print it
    for big in (999999.9999995, 1e6, -1234567.5, 1e11):
        assert R.table_rows(np.array([[big]])) is None
        _all_agree(np.array([[big, 1.0]]))


def test_huge_tiny_and_non_finite_values():
    tiny = np.array([[1e-300, -1e-300, 5e-324, 1e-7, 4.4e-7]])
    assert _all_agree(tiny) == b"0.000000 " * 4 + b"0.000000\n"
    huge = np.array([[1e15, -1e300, 2.0**53, 1.0]])
    assert R.table_rows(huge) is None and R.digit_rows(huge, 6) is None
    assert R.format_rows(huge, 6) == R.percent_rows(huge, 6)
    assert R.format_rows(huge, 6).split()[0] == b"1000000000000000.000000"
    for bad in (np.nan, np.inf, -np.inf):  # refused by the fast formatters, printed by %
        v = np.array([[1.0, bad]])
        assert R.table_rows(v) is None and R.digit_rows(v, 6) is None
        assert R.format_rows(v, 6) == R.percent_rows(v, 6)
    assert R.format_rows(np.array([[np.nan, -np.inf]]), 6) == b"nan -inf\n"


def test_shapes_and_block_seams(monkeypatch):
    assert R.table_rows(np.zeros((3, 0))) == b"\n\n\n"
    assert R.table_rows(np.zeros((0, 4))) == b""
    assert R.table_rows(np.array([[1.5]])) == b"1.500000\n"
    v = np.random.default_rng(3).normal(0, 100, (101, 7))
    monkeypatch.setattr(R, "_TABLE_BLOCK", 20)  # 2 rows a block: many seams
    assert R.table_rows(v) == R.percent_rows(v, 6)
    v[57, 3] = np.nan  # one block declines: the whole call does (the caller falls back)
    assert R.table_rows(v) is None


def test_random_magnitudes_and_other_decimals():
    rng = np.random.default_rng(11)
    v = rng.normal(0, 1, (2000, 9)) * 10.0 ** rng.integers(-9, 6, (2000, 9))
    _all_agree(v)
    for d in (0, 1, 3, 9):  # other decimals: the digit formatter
        assert R.format_rows(v, d) == R.percent_rows(v, d)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(min_value=-2e6, max_value=2e6, allow_nan=False, allow_subnormal=True),
                min_size=1, max_size=40))
def test_any_float_prints_like_percent_formatting(xs):
    _all_agree(np.array(xs, dtype=np.float64)[None])


# -- real values: every shared take converted, every shared BVH as read --------------------

def _takes(shared):
    out = []
    for base in (shared / "kinect", shared / "dev" / "kinect"):
        out += [p for p in sorted(base.glob("*/*")) if p.is_file() and p.suffix != ".md"]
    return out


@pytest.mark.shared
def test_real_takes_and_bvhs_print_like_percent_formatting(shared_data):
    from armature.errors import ArmatureError
    from armature.motion import convert_file

    seen = 0
    for path in _takes(shared_data):
        try:
            motion, _ = convert_file(path)
        except ArmatureError:  # a take refused on purpose (no tracked body)
            continue
        _all_agree(channel_values(motion))
        seen += 1
    for path in sorted(shared_data.rglob("*.bvh")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            motion = read_bvh(path)
        values = channel_values(motion)
        _all_agree(values)
        seen += 1
    assert seen >= 20
