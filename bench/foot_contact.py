"""Foot contact quality of retargeted motion (issue 23 part 4), lock off and on.

Every character (``armature skeleton`` of each ``dev/cases/*`` and ``cases/*`` mesh, cached
in --cache) × every CMU clip in ``../shared/data/clips`` (and ``mb2_extra``) is retargeted
with ``feet=None`` and ``feet="lock"``. All figures are in % of the character's height
(its rest skeleton's extent along up, head top to the lowest foot point):

- **slide**: for each contact phase of each foot point (heel, toe), the largest horizontal
  distance between two positions of the target's point during the phase; p95 over the
  phases of the clip. Target ≤ 1.0 and never more with the lock than without it.
- **float**: per stance frame (a source foot point in contact), the lowest target foot
  point's height above the floor; p95. Target ≤ 0.5.
- **pen**: the largest depth of the lowest target foot point under the floor over all
  frames. Target ≤ 0.5.
- **hand**: frames (%) of the walks where a target wrist or hand tip is inside the
  pelvis — at the height of the hip joints (± a tenth of the hip-to-knee length), closer
  to the hips' centre line sideways than the hip joint and within the thigh's thickness
  (half the hip spacing) front to back. Reported beside the same measure on the source.

The floor is the target's rest floor (its lowest rest foot point), which is where
``retarget`` promises to put it. The foot points are the ankle, the toe End Site (and a
toe joint's, when there is one) and a *heel*: the rest ankle dropped onto the rest floor,
carried by the ankle. Contact phases come from the **source** clip, not from the code under
test: a source foot point is in contact while it moves slower than 0.3 leg
lengths per second (positions smoothed by a Gaussian of 12.5 ms) and is within 3 % of a
leg length of its own lowest height within ±0.75 s (the capture floor is not level: it
drifts by ~2 % of a leg along the walk), for at least 3 frames. The source's own slide
by the same measure is printed with each clip (mocap jitter and real slips). The first frames of every clip (the converter's rest pose and its
ease-in) are skipped by a rule: the first frame after which the legs' frame-to-frame
acceleration stays within 1.5 × the clip's own 99th percentile, and at least frame 10.

    .venv/bin/python bench/foot_contact.py [--cache /tmp/armature_foot_skeletons]
        [--json OUT.json] [--baseline OLD.json] [--clips walk run] [--characters NAME ...]

``ARMATURE_BENCH_CODE=installed`` measures the ``armature`` on ``sys.path`` (e.g. an export
of an older commit on PYTHONPATH) instead of this tree.

Measured 2026-12-25 (25 characters × 10 clips = 250 pairs; before = commit 6578cd2), % of
the character's height:

=================  ======================  ======================
lock on            before                  after
=================  ======================  ======================
slide p95          median 1.51, max 4.05   median 0.08, max 0.51
stance float p95   median 2.13, max 10.17  median 0.00, max 0.02
penetration max    median 0.88, max 6.55   median 0.00, max 0.00
pairs meeting all  1                       250
lock slide > off   51 pairs (14/25 runs)   0 pairs
=================  ======================  ======================

Without the lock (the legs as aimed; the floor now goes under the flat feet, and a toe that
would dig in turns up): stance float p95 median 2.13 → 0.54 (max 10.17 → 4.65), penetration
max median 0.88 → 0.89 (max 6.55 → 6.03), slide unchanged (median 2.2: the source's own,
scaled, plus the proportions'). The lock is what keeps feet planted and on the floor.
Hands inside the pelvis on the walks: up to 80 % of the frames before (quaternius_witch_zup,
mb2 walk), 0 after.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if os.environ.get("ARMATURE_BENCH_CODE") != "installed":  # this tree's code, not the venv's
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from armature.bvh import Motion, forward_kinematics, read_bvh  # noqa: E402
from armature.retarget import retarget  # noqa: E402
from armature.retarget.names import SIDES, joint_roles  # noqa: E402
from armature.shared_data import shared_data_dir  # noqa: E402

SLOW_LEGS_PER_S = 0.3
FLOOR_WINDOW_S = 0.75
SMOOTH_S = 0.0125
LOW_LEGS = 0.03
MIN_FRAMES = 3
MIN_START = 10


# -- data -------------------------------------------------------------------------------

def case_dirs(shared: Path) -> list[Path]:
    out = sorted((shared / "dev" / "cases").glob("*")) + sorted((shared / "cases").glob("*"))
    return [c for c in out if (c / "mesh.ply").exists()]


def skeleton_of(case: Path, cache: Path) -> Path | None:
    """The cached ``armature skeleton`` BVH of a case (made on first use); None if refused."""
    out = cache / f"{case.name}.bvh"
    if out.exists() and out.stat().st_size:
        return out
    if (cache / f"{case.name}.refused").exists():
        return None
    cache.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-c", "import sys; from armature.cli import main; sys.exit(main())",
           "skeleton", str(case / "mesh.ply"), "-o", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        (cache / f"{case.name}.refused").write_text(r.stderr)
        return None
    return out


def clip_paths(shared: Path) -> list[Path]:
    d = shared / "clips"
    return sorted(d.glob("*.bvh")) + sorted((d / "mb2_extra").glob("*.bvh"))


def motion_start(motion: Motion) -> int:
    """First frame after the converter's rest pose and ease-in (see the module docstring)."""
    pos, _ = forward_kinematics(motion)
    roles = joint_roles(motion.skeleton.names, motion.skeleton.parents)
    legs = [roles[s + r] for s in SIDES for r in ("UpperLeg", "LowerLeg", "Ankle") if s + r in roles]
    p = pos[:, legs] - pos[:, :1]
    acc = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1).max(axis=1)  # acc[i]: frame i+1
    ref = np.percentile(acc[40:], 99) if len(acc) > 80 else np.percentile(acc, 99)
    bad = np.nonzero(acc[:40] > 1.5 * ref)[0]
    return max(MIN_START, int(bad[-1]) + 3 if len(bad) else 1)


def cut(motion: Motion, start: int) -> Motion:
    return Motion(motion.skeleton, motion.frame_time, motion.rotations[start:],
                  motion.translations[start:])


# -- geometry ---------------------------------------------------------------------------

# (rest_positions and subtree are spelled out here, not taken from armature: with
# ARMATURE_BENCH_CODE=installed this bench measures older trees that lack them)
def rest_positions(skel) -> np.ndarray:
    pos = np.zeros((skel.num_joints, 3))
    for j, p in enumerate(skel.parents.tolist()):
        pos[j] = skel.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def subtree(skel, j: int) -> list[int]:
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(skel.children(k))
    return out


def foot_points(skel, rest: np.ndarray, roles: dict, up: np.ndarray) -> dict:
    """{side: [(name, joint, local offset), ...]}: heel, toe end sites, toe joints, ankle.
    Offsets are in the joint's frame at rest (BVH rest rotations are identity)."""
    out = {}
    for s in SIDES:
        a = roles.get(s + "Ankle")
        if a is None:
            continue
        below = subtree(skel, a)
        pts = [(s + "Ankle", a, np.zeros(3))]
        for j in below[1:]:
            pts.append((skel.names[j], j, np.zeros(3)))
        for j in below:
            if j in skel.end_sites:
                pts.append(("toe" if j == a else skel.names[j] + "_end", j,
                            np.asarray(skel.end_sites[j], float)))
        low = min(float((rest[j] + o) @ up) for _, j, o in pts)
        pts.append(("heel", a, -(float(rest[a] @ up) - low) * up))
        out[s] = pts
    return out


def point_tracks(pos: np.ndarray, quat: np.ndarray, pts) -> dict[str, np.ndarray]:
    out = {}
    for name, j, off in pts:
        if np.any(off):
            out[name] = pos[:, j] + Rotation.from_quat(quat[:, j]).apply(off)
        else:
            out[name] = pos[:, j].copy()
    return out


def contact_key(name: str) -> str:
    return "heel" if name == "heel" else ("ankle" if name.endswith("Ankle") else "toe")


def source_contacts(tracks: dict, up: np.ndarray, leg: float, dt: float) -> dict[str, np.ndarray]:
    """Contact flags of each source foot point (see the module docstring)."""
    out = {}
    for name, x in tracks.items():
        h = x @ up
        xs = ndimage.gaussian_filter1d(x, max(SMOOTH_S / dt, 0.5), axis=0, mode="nearest")
        v = np.linalg.norm(np.gradient(xs, axis=0), axis=1) / dt
        w = 2 * int(round(FLOOR_WINDOW_S / dt)) + 1
        c = (v < SLOW_LEGS_PER_S * leg) & (h - ndimage.minimum_filter1d(h, w, mode="nearest")
                                           < LOW_LEGS * leg)
        c = ndimage.binary_opening(np.pad(c, MIN_FRAMES), np.ones(MIN_FRAMES))[MIN_FRAMES:-MIN_FRAMES]
        out[name] = c
    return out


def phase_slides(x: np.ndarray, c: np.ndarray, up: np.ndarray) -> list[float]:
    horiz = x - np.outer(x @ up, up)
    labels, n = ndimage.label(c)
    out = []
    for k in range(1, n + 1):
        p = horiz[labels == k]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        out.append(float(d.max()))
    return out


def leg_length(rest: np.ndarray, roles: dict) -> float:
    v = []
    for s in SIDES:
        ch = [roles.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
        if None not in ch:
            v.append(float(np.linalg.norm(np.diff(rest[ch], axis=0), axis=1).sum()))
    return float(np.mean(v))


def axis_vector(label: str) -> np.ndarray:
    return np.eye(3)["xyz".index(label[1].lower())] * (1.0 if label[0] == "+" else -1.0)


def hand_in_hips(pos: np.ndarray, quat: np.ndarray, skel, roles: dict, up: np.ndarray) -> float:
    """% of frames where a wrist or hand tip is inside the pelvis (module docstring)."""
    need = ["Hips"] + [s + r for s in SIDES for r in ("UpperLeg", "LowerLeg", "Wrist")]
    if any(r not in roles for r in need):
        return float("nan")
    hips = pos[:, roles["Hips"]]
    lh, rh = pos[:, roles["LeftUpperLeg"]], pos[:, roles["RightUpperLeg"]]
    mid = 0.5 * (lh + rh)
    right = rh - lh
    right -= np.einsum("fi,i->f", right, up)[:, None] * up
    half = np.linalg.norm(right, axis=1)
    right /= half[:, None]
    half = 0.5 * half
    fwd = np.cross(up, right)
    thigh = np.linalg.norm(pos[:, roles["LeftLowerLeg"]] - lh, axis=1)
    inside = np.zeros(len(pos), bool)
    for s in SIDES:
        w = roles[s + "Wrist"]
        pts = [pos[:, w]]
        if w in skel.end_sites:
            pts.append(pos[:, w] + Rotation.from_quat(quat[:, w]).apply(skel.end_sites[w]))
        for p in pts:
            d = p - mid
            lat = np.abs(np.einsum("fi,fi->f", d, right))
            dep = np.abs(np.einsum("fi,fi->f", d, fwd))
            hgt = np.einsum("fi,i->f", p - hips, up)
            low = np.einsum("fi,i->f", mid - hips, up) - 0.1 * thigh
            inside |= (lat < half) & (dep < half) & (hgt > low) & (hgt < 0.1 * thigh)
    return 100.0 * float(inside.mean())


# -- one pair ---------------------------------------------------------------------------

def measure(skel, clip: Motion, clip_name: str, src_info: dict) -> dict:
    """Metrics of one character × clip, lock off and on."""
    rest = rest_positions(skel)
    roles_t = joint_roles(skel.names, skel.parents)
    out = {}
    for mode in ("none", "lock"):
        t0 = time.perf_counter()
        motion, rep = retarget(skel, clip, feet=None if mode == "none" else "lock")
        dt_run = time.perf_counter() - t0
        up = axis_vector(rep["target_up"])
        pts = foot_points(skel, rest, roles_t, up)
        all_rest = [(rest[j] + o) @ up for side in pts.values() for _, j, o in side]
        floor = float(min(all_rest))
        top = max(float(rest[j] @ up) for j in range(skel.num_joints))
        top = max([top] + [float((rest[j] + np.asarray(e)) @ up) for j, e in skel.end_sites.items()])
        height = top - floor
        pos, quat = forward_kinematics(motion)
        slides, lowest = [], None
        stance = np.zeros(motion.num_frames, bool)
        for s, side in pts.items():
            tr = point_tracks(pos, quat, side)
            lo = np.min([x @ up for x in tr.values()], axis=0)
            lowest = lo if lowest is None else np.minimum(lowest, lo)
            sc = src_info["contacts"].get(s, {})
            for name, x in tr.items():
                key = contact_key(name)
                if key == "ankle" or key not in sc:
                    continue
                c = sc[key]
                stance |= c
                slides += phase_slides(x, c, up)
        h = lowest - floor
        pct = 100.0 / height
        res = {
            "slide_p95": pct * float(np.percentile(slides, 95)) if slides else float("nan"),
            "slide_max": pct * float(np.max(slides)) if slides else float("nan"),
            "phases": len(slides),
            "float_p95": pct * float(np.percentile(np.maximum(h[stance], 0), 95))
            if stance.any() else float("nan"),
            "pen_max": pct * float(max(0.0, -h.min())),
            "pen_p99": pct * float(max(0.0, -np.percentile(h, 1))),
            "seconds": dt_run,
        }
        if clip_name.startswith("walk"):
            res["hand_in_hips_pct"] = hand_in_hips(pos, quat, skel, roles_t, up)
        out[mode] = res
    return out


def source_info(clip: Motion) -> dict:
    """Source contacts per side: {'heel': flags, 'toe': flags} (a toe joint's and the toe
    End Site's flags or-ed into 'toe')."""
    skel = clip.skeleton
    roles = joint_roles(skel.names, skel.parents)
    pos, quat = forward_kinematics(clip)
    rest = rest_positions(skel)
    # source up: the axis along which head minus hips points, on average
    d = (pos[:, roles["Head"]] - pos[:, roles["Hips"]]).mean(axis=0)
    up = np.eye(3)[int(np.argmax(np.abs(d)))] * np.sign(d[int(np.argmax(np.abs(d)))])
    leg = float(np.median(sum(np.linalg.norm(pos[:, roles[s + b]] - pos[:, roles[s + a]], axis=1)
                              for s in ("Left",) for a, b in (("UpperLeg", "LowerLeg"),
                                                               ("LowerLeg", "Ankle")))))
    pts = foot_points(skel, rest, roles, up)
    contacts, slides = {}, []
    for s, side in pts.items():
        tr = point_tracks(pos, quat, side)
        c = source_contacts(tr, up, leg, clip.frame_time)
        per = {}
        for name, flags in c.items():
            key = contact_key(name)
            if key == "ankle":
                continue
            per[key] = per[key] | flags if key in per else flags
        contacts[s] = per
        for name, x in tr.items():
            key = contact_key(name)
            if key != "ankle":
                slides += phase_slides(x, per[key], up)
    hand = hand_in_hips(pos, quat, skel, roles, up)
    tall = float(np.median(np.ptp(pos @ up, axis=1)))  # the source's own standing extent
    slide = 100 * float(np.percentile(slides, 95)) / tall if slides else float("nan")
    return {"contacts": contacts, "hand_in_hips_pct": hand, "slide_p95": slide}


# -- table ------------------------------------------------------------------------------

COLS = ("slide_p95", "float_p95", "pen_max")


def fmt(v: float) -> str:
    return "   -  " if v != v else f"{v:6.2f}"


def print_table(rows: list[dict], baseline: dict | None) -> None:
    head = f"{'character':28s} {'clip':14s}  " + "  ".join(
        f"{c + '/' + m:>14s}" for c in COLS for m in ("off", "lock"))
    if baseline:
        head += "   | before lock: " + " ".join(f"{c:>9s}" for c in COLS)
    print(head)
    for r in rows:
        line = f"{r['character'][:28]:28s} {r['clip'][:14]:14s}  " + "  ".join(
            f"{fmt(r['none'][c]):>14s}" if m == "none" else f"{fmt(r['lock'][c]):>14s}"
            for c in COLS for m in ("none", "lock"))
        if baseline:
            b = baseline.get((r["character"], r["clip"]))
            if b:
                line += "   |              " + " ".join(f"{fmt(b['lock'][c]):>9s}" for c in COLS)
        print(line)
    print(summary_lines(rows, baseline))


def summary(rows: list[dict], mode: str) -> dict:
    out = {}
    for c in COLS:
        v = np.array([r[mode][c] for r in rows], float)
        v = v[np.isfinite(v)]
        out[c] = {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)),
                  "max": float(v.max())} if len(v) else {}
    lim = {"slide_p95": 1.0, "float_p95": 0.5, "pen_max": 0.5}
    out["pairs"] = len(rows)
    out["pairs_meeting_all"] = int(sum(
        all(not (r[mode][c] > lim[c]) for c in COLS) for r in rows))
    out["lock_slide_worse_than_off"] = int(sum(
        r["lock"]["slide_p95"] > r["none"]["slide_p95"] + 1e-9 for r in rows)) if mode == "lock" else None
    return out


def summary_lines(rows: list[dict], baseline: dict | None) -> str:
    lines = []
    for mode in ("none", "lock"):
        s = summary(rows, mode)
        lines.append(f"SUMMARY {mode:5s} ({s['pairs']} pairs, {s['pairs_meeting_all']} meet all "
                     "targets" + (f", lock slide > off in {s['lock_slide_worse_than_off']}"
                                  if mode == "lock" else "") + "): " + "  ".join(
            f"{c} median {s[c]['median']:.2f} p90 {s[c]['p90']:.2f} max {s[c]['max']:.2f}"
            for c in COLS if s[c]))
    if baseline:
        old = [b for b in baseline.values()]
        for mode in ("none", "lock"):
            s = summary(old, mode)
            lines.append(f"BEFORE  {mode:5s} ({s['pairs']} pairs, {s['pairs_meeting_all']} meet all "
                         "targets" + (f", lock slide > off in {s['lock_slide_worse_than_off']}"
                                      if mode == "lock" else "") + "): " + "  ".join(
                f"{c} median {s[c]['median']:.2f} p90 {s[c]['p90']:.2f} max {s[c]['max']:.2f}"
                for c in COLS if s[c]))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", default="/tmp/armature_foot_skeletons",
                    help="folder for the characters' generated skeletons")
    ap.add_argument("--json", default=None, help="write every figure here")
    ap.add_argument("--baseline", default=None, help="a --json of an earlier run, shown beside")
    ap.add_argument("--clips", nargs="*", default=None, help="clip names (default: all)")
    ap.add_argument("--characters", nargs="*", default=None, help="case names (default: all)")
    a = ap.parse_args()
    shared = shared_data_dir()
    if shared is None:
        sys.exit("foot_contact: the shared data folder is missing (ARMATURE_SHARED_DATA)")
    shared = Path(shared)
    clips = []
    for p in clip_paths(shared):
        if a.clips and p.stem not in a.clips:
            continue
        m = read_bvh(p)
        start = motion_start(m)
        m = cut(m, start)
        clips.append((p.stem, m, source_info(m), start))
        hand = clips[-1][2]["hand_in_hips_pct"]
        print(f"clip {p.stem}: frames {start}.. ({m.num_frames} frames); the source's own slide "
              f"p95 {clips[-1][2]['slide_p95']:.2f} % of its extent"
              + (f"; source hand in hips {hand:.1f} % of frames" if p.stem.startswith("walk")
                 else ""), flush=True)
    rows = []
    for case in case_dirs(shared):
        if a.characters and case.name not in a.characters:
            continue
        path = skeleton_of(case, Path(a.cache))
        if path is None:
            print(f"{case.name}: refused by armature skeleton (not a human), skipped")
            continue
        skel = read_bvh(path).skeleton
        for name, clip, info, _ in clips:
            r = measure(skel, clip, name, info)
            rows.append({"character": case.name, "clip": name, **r})
    baseline = None
    if a.baseline:
        old = json.loads(Path(a.baseline).read_text())["rows"]
        baseline = {(r["character"], r["clip"]): r for r in old}
    print_table(rows, baseline)
    walks = [r for r in rows if "hand_in_hips_pct" in r["lock"]]
    if walks:
        v = np.array([r["lock"]["hand_in_hips_pct"] for r in walks])
        print(f"hands inside the pelvis on the walks (lock): median {np.nanmedian(v):.1f} % of "
              f"frames, max {np.nanmax(v):.1f} % ({walks[int(np.nanargmax(v))]['character']})")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "summary": {
            m: summary(rows, m) for m in ("none", "lock")}}, indent=1))


if __name__ == "__main__":
    main()
