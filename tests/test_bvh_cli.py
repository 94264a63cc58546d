"""``armature bvh info`` / ``armature bvh convert``."""

from __future__ import annotations

import json

import numpy as np

from armature.bvh import forward_kinematics, read_bvh
from armature.cli import main
from tests.test_bvh import TINY


def test_info_text_and_json(tmp_path, capsys):
    p = tmp_path / "t.bvh"
    p.write_text(TINY.replace("Frames: 3", "Frames: 4"))
    assert main(["bvh", "info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "joints:    2 (1 end sites, roots: Hips)" in out
    assert "frames:    3 at 2 fps" in out and "ZXY x2" in out
    assert "warning:" in out and "Frames: 4 but there are 3 data rows" in out
    assert main(["bvh", "info", "--json", "--joints", str(p)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 3 and info["rotation_orders"] == {"ZXY": 2}
    assert info["joint_list"][1] == {"name": "Spine", "parent": "Hips",
                                     "channels": ["Zrotation", "Xrotation", "Yrotation"]}


def test_convert_order_and_fps(tmp_path, capsys):
    src, dst = tmp_path / "t.bvh", tmp_path / "out" / "o.bvh"
    src.write_text(TINY)
    assert main(["bvh", "convert", str(src), "-o", str(dst), "--order", "yxz", "--fps", "4"]) == 0
    m, ref = read_bvh(dst), read_bvh(src)
    assert m.fps == 4 and m.num_frames == 5
    assert {m.skeleton.rotation_order(j) for j in range(2)} == {"YXZ"}
    np.testing.assert_allclose(forward_kinematics(m)[0][::2], forward_kinematics(ref)[0], atol=1e-6)


def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text(TINY.replace("Xrotation Yrotation\n    End", "Xrotation Yrot\n    End"))
    dst = tmp_path / "o.bvh"
    assert main(["bvh", "convert", str(bad), "-o", str(dst)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.bvh: line 9: unknown channel 'Yrot'" in err
    good = tmp_path / "good.bvh"
    good.write_text(TINY)
    assert main(["bvh", "convert", str(good), "-o", str(dst), "--order", "XXZ"]) == 2
    assert "rotation order" in capsys.readouterr().err
    assert main(["bvh", "info", str(tmp_path / "missing.bvh")]) == 2
    assert "missing.bvh" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bvh", "good.bvh"]
