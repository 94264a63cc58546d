"""The synthetic mannequin: closed manifold surface, true joints, parts, determinism."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.synthetic import CANONICAL_JOINTS, END_POINTS, SEGMENTS, make_mannequin, transform


@pytest.fixture(scope="module", params=["t", "a", "down"])
def mannequin(request):
    return make_mannequin(request.param)


def test_closed_manifold_genus_zero(mannequin):
    tm = mannequin.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.euler_number == 2  # one genus-0 surface: arms do not fuse with the torso
    assert len(tm.split(only_watertight=False)) == 1
    assert tm.volume > 0  # outward normals
    assert 0.04 < tm.volume < 0.09  # m^3, a plausible 1.75 m body
    assert 2000 < len(mannequin.vertices) < 6000
    assert mannequin.vertices.dtype == np.float64 and mannequin.faces.dtype == np.int64


def test_axes_units_and_joints(mannequin):
    m = mannequin
    assert set(m.joints) == set(CANONICAL_JOINTS) | set(END_POINTS)
    v = m.vertices
    assert v[:, 1].min() == pytest.approx(0.0, abs=0.01)
    assert v[:, 1].max() == pytest.approx(1.75, abs=0.01)
    assert m.joints["HeadTop"][1] == pytest.approx(1.75, abs=0.01)
    # character's left at +X, feet forward (+Z)
    assert m.joints["LeftWrist"][0] > 0.1 > -0.1 > m.joints["RightWrist"][0]
    assert m.joints["LeftHip"][0] > 0 > m.joints["RightHip"][0]
    for side in ("Left", "Right"):
        assert m.joints[f"{side}ToeTip"][2] - m.joints[f"{side}Ankle"][2] > 0.1
    assert v[:, 2].max() > 0.15 and v[:, 2].min() > -0.15  # toes stick out in front
    # every joint lies inside the surface
    tm = m.to_trimesh()
    inside = tm.contains(np.array([m.joints[j] for j in CANONICAL_JOINTS]))
    assert inside.all()


def test_vertex_bone_follows_nearest_axis(mannequin):
    m = mannequin
    assert m.vertex_bone.shape == (len(m.vertices),)
    assert set(np.unique(m.vertex_bone)) == set(range(len(SEGMENTS)))
    # a vertex's bone axis is (nearly always) among its two closest axes
    ends = m.segment_endpoints()
    a, b = ends[:, 0], ends[:, 1]
    p = m.vertices[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)
    rank = (d < d[np.arange(len(d)), m.vertex_bone][:, None]).sum(1)
    assert np.mean(rank <= 1) > 0.9


def test_arm_pose_angles():
    for pose, lo, hi in (("t", -1, 1), ("a", 40, 50), ("down", 65, 75)):
        m = make_mannequin(pose, target_vertices=None, resolution=60)
        d = m.joints["LeftWrist"] - m.joints["LeftShoulder"]
        ang = np.degrees(np.arctan2(-d[1], d[0]))
        assert lo <= ang <= hi, (pose, ang)


def test_deterministic_and_seeded():
    a = make_mannequin("a", resolution=80)
    b = make_mannequin("a", resolution=80)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    c = make_mannequin("a", resolution=80, seed=3)
    d = make_mannequin("a", resolution=80, seed=3)
    np.testing.assert_array_equal(c.vertices, d.vertices)
    assert not np.allclose(c.joints["LeftWrist"], a.joints["LeftWrist"])
    assert c.joints["HeadTop"][1] == pytest.approx(1.75, abs=0.01)


def test_height_and_proportions():
    m = make_mannequin("t", height=1.2, proportions={"arm_length": 1.2}, resolution=80)
    assert m.vertices[:, 1].max() == pytest.approx(1.2, abs=0.01)
    with pytest.raises(ValueError):
        make_mannequin("t", proportions={"tail": 2.0})
    with pytest.raises(ValueError):
        make_mannequin("sitting")


def test_transform(mannequin):
    r = Rotation.from_euler("xyz", [30, 70, -20], degrees=True)
    t = transform(mannequin, rotation=r, scale=100.0, translation=(1, 2, 3))
    np.testing.assert_allclose(t.vertices, 100 * r.apply(mannequin.vertices) + [1, 2, 3])
    np.testing.assert_allclose(t.joints["Head"], 100 * r.apply(mannequin.joints["Head"]) + [1, 2, 3])
    np.testing.assert_allclose(t.up, r.apply([0, 1, 0]), atol=1e-12)
    assert t.height == pytest.approx(175.0)
    np.testing.assert_array_equal(t.faces, mannequin.faces)
