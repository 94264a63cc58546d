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


def test_vertex_bone_is_the_nearest_reachable_bone_in_skin_terms(mannequin):
    """vertex_bone names the bone whose joint should dominate the vertex in a skin (a joint
    owns the segments to its children): the owner of the nearest bone axis over all
    segments, unless that axis lies behind another part of the surface."""
    m = mannequin
    assert m.vertex_bone.shape == (len(m.vertices),) and m.vertex_bone.dtype == np.int64
    assert set(np.unique(m.vertex_bone)) == set(range(len(SEGMENTS)))
    ends = m.segment_endpoints()
    a, b = ends[:, 0], ends[:, 1]
    p = m.vertices[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    q = a + t[..., None] * ab
    d = np.linalg.norm(p - q, axis=-1)
    owner = np.array([s for s, _ in SEGMENTS])
    label_owner = owner[m.vertex_bone]
    nearest = d <= d.min(axis=1, keepdims=True) * (1 + 1e-9)  # ties: a shared joint
    agrees = (nearest & (owner[None] == label_owner[:, None])).any(axis=1)
    assert agrees.mean() >= 0.99
    # Where the label is not the nearest axis's joint, that axis is behind the surface
    # (checked on the triangles, independently of the analytic body the labels use).
    idx = np.flatnonzero(~agrees)
    if len(idx):
        v = m.vertices[idx]
        target = q[idx, np.argmin(d[idx], axis=1)]
        length = np.linalg.norm(target - v, axis=1)
        direc = (target - v) / length[:, None]
        loc, ray, _ = m.to_trimesh().ray.intersects_location(v + 1e-4 * direc, direc)
        before = np.linalg.norm(loc - v[ray], axis=1) < length[ray] - 1e-4
        blocked = np.zeros(len(idx), dtype=bool)
        blocked[ray[before]] = True
        assert (~blocked).sum() <= 0.001 * len(m.vertices)
    # Past the joints the neighbouring joint owns the flesh: the heel (behind and below the
    # ankle) is the foot's, the flesh between the Neck and Head joints the neck's.
    J = m.joints
    for side in ("Left", "Right"):
        ank = J[f"{side}Ankle"]
        heel = ((m.vertices[:, 2] < ank[2] - 0.03) & (m.vertices[:, 1] < ank[1] - 0.03)
                & (np.abs(m.vertices[:, 0] - ank[0]) < 0.06))
        assert heel.sum() > 20
        assert np.all(m.vertex_bone[heel] == SEGMENTS.index((f"{side}Ankle", f"{side}ToeTip")))
    neck = ((m.vertices[:, 1] > J["Neck"][1]) & (m.vertices[:, 1] < J["Head"][1] - 0.01)
            & (np.abs(m.vertices[:, 0]) < 0.1))
    assert (label_owner[neck] == "Neck").mean() > 0.9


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
