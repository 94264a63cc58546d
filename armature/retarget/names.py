"""Joint names → body roles, for the naming families humanoid rigs use.

A *role* is what a joint does in the body, independent of what a tool calls it: ``Hips``,
``Chest`` (where the arms branch off the spine), ``Neck``, ``Head``, ``HeadEnd`` and, per
side, ``LeftCollar``, ``LeftUpperArm`` (the shoulder joint), ``LeftLowerArm`` (elbow),
``LeftWrist``, ``LeftHand``, ``LeftHandTip``, ``LeftUpperLeg`` (hip joint), ``LeftLowerLeg``
(knee), ``LeftAnkle`` and ``LeftToe``.

Names are first split into a side and a body-part token (``mixamorig:LeftForeArm`` →
Left, ``forearm``; ``upperarm01.L`` → Left, ``upperarm``; ``SHOULDER_LEFT`` → Left,
``shoulder``; ``LThumb`` → Left, ``thumb``; ``J_Bip_L_UpperArm`` → Left, ``upperarm``).
Tokens that mean different things in different families are resolved by the hierarchy,
walking each limb from the body outwards:

- ``shoulder`` is the collarbone when an upper-arm joint (``Arm``, ``UpperArm``) hangs below
  it (CMU MotionBuilder, Mixamo, Unity/VRM), else the upper arm itself (Biovision, 3ds Max,
  MocapBank, Kinect, our canonical skeleton);
- ``hand`` is the wrist unless a ``wrist`` joint is above it (Kinect: WristLeft → HandLeft);
- ``hip`` is the thigh unless an ``UpLeg``/``Thigh`` joint is below it, and ``hipjoint``
  (CMU ``LHipJoint``) / a sided ``pelvis`` is the pelvis branch (folded, never mapped);
- ``foot`` is the ankle unless an ``ankle`` joint is above it (Kinect: AnkleLeft → FootLeft);
- ``Chest`` is the lowest common ancestor of the two upper arms and the neck, and ``Hips``
  that of the two thighs and the chest, whatever they are called (MakeHuman's ``Root``/``root``, Unreal's
  ``pelvis``, Kinect's ``SpineBase``).

Joints whose name starts with ``__`` (MakeHuman helper joints) and twist/roll bones never
get a role.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

SIDES = ("Left", "Right")
TORSO_ROLES = ("Hips", "Chest", "Neck", "Head", "HeadEnd")
LIMB_PARTS = ("Collar", "UpperArm", "LowerArm", "Wrist", "Hand", "HandTip",
              "UpperLeg", "LowerLeg", "Ankle", "Toe")
# Role priority order (when one joint holds two roles, the first one found in the other
# skeleton wins).
ROLES = TORSO_ROLES + tuple(s + p for s in SIDES for p in LIMB_PARTS)
# Roles that define the body's pose (used for degeneracy checks and the report).
CORE_ROLES = ("Hips", "Chest", "Neck", "Head") + tuple(
    s + p for s in SIDES for p in ("UpperArm", "LowerArm", "Wrist", "UpperLeg", "LowerLeg", "Ankle"))

# Body-part token (lower case, no separators, no trailing digits) → kind.
_KINDS = {
    # torso
    "hips": "hips", "hipcenter": "hips", "spinebase": "hips", "pelvis": "hips",
    "spine": "spine", "spinemid": "spine", "spinenavel": "spine", "lowerback": "spine",
    "ab": "spine", "abdomen": "spine", "abs": "spine", "torso": "spine", "chest": "spine",
    "upperchest": "spine", "spineshoulder": "spine", "spinechest": "spine", "back": "spine",
    "waist": "spine", "spinelower": "spine", "spineupper": "spine", "upperback": "spine",
    "neck": "neck", "upperneck": "neck", "neckupper": "neck", "lowerneck": "neck",
    "necklower": "neck", "shouldercenter": "neck", "neckbase": "neck",
    "head": "head",
    "headtop": "headend", "headend": "headend", "headtopend": "headend", "headsite": "headend",
    "headtip": "headend", "skull": "headend",
    # arms
    "collar": "collar", "clavicle": "collar", "collarbone": "collar", "clav": "collar",
    "shoulder": "shoulder", "shldr": "shoulder",
    "arm": "upperarm", "upperarm": "upperarm", "uparm": "upperarm", "humerus": "upperarm",
    "armupper": "upperarm",
    "forearm": "forearm", "lowerarm": "forearm", "loarm": "forearm", "elbow": "forearm",
    "armlower": "forearm", "ulna": "forearm",
    "wrist": "wrist",
    "hand": "hand", "palm": "hand",
    "handtip": "handtip", "handend": "handtip", "fingertip": "handtip", "fingers": "handtip",
    # legs
    "hipjoint": "hipbranch",
    "hip": "hip",
    "upleg": "upleg", "upperleg": "upleg", "thigh": "upleg", "femur": "upleg",
    "legupper": "upleg",
    "leg": "knee", "lowerleg": "knee", "loleg": "knee", "knee": "knee", "shin": "knee",
    "calf": "knee", "tibia": "knee", "leglower": "knee",
    "ankle": "ankle",
    "foot": "foot",
    "toe": "toe", "toes": "toe", "toebase": "toe", "ball": "toe", "toesbase": "toe",
}
# Preferred token within a kind (lower is better), e.g. "Neck" over "lowerneck".
_PRIORITY = {"lowerneck": 1, "necklower": 1, "shouldercenter": 1, "neckbase": 1}
_PREFIXES = re.compile(
    r"^(?:valvebiped[._ ]?|bip0*1[._ ]?|bip[._ ]|j[._]bip[._]|cc[._]base[._]|def[-_.]|org[-_.]|"
    r"mch[-_.]|jnt[._]|joint[._]|b[._]|character\d*[._])", re.I)
_SIDE_WORD = re.compile(r"left|right", re.I)
_SIDE_SUFFIX = re.compile(r"[._\- ]([lr])$", re.I)
_SIDE_PREFIX = re.compile(r"^([lr])[._\- ]", re.I)
_SIDE_PREFIX_CAMEL = re.compile(r"^([LR])(?=[A-Z][a-z])|^([lr])(?=[A-Z])")  # LThumb, lShldr
_SIDE_PREFIX_LOWER = re.compile(r"^([lr])(hand|fingers|thumb|foot|toe|toes|arm|forearm|uparm|"
                                r"loarm|upleg|loleg|leg|shoulder|collar|clavicle|elbow|wrist|"
                                r"knee|ankle|hip|hipjoint|index|middle|ring|pinky)\d*$")


@dataclass(frozen=True)
class ParsedName:
    """A joint name split into ``side`` ("Left", "Right" or None) and a body-part ``token``
    (lower case, separators and trailing digits removed); ``kind`` is the token's body-part
    class (None when unknown); ``helper`` marks joints never to map (``__`` helpers,
    twist/roll bones)."""

    side: str | None
    token: str
    kind: str | None
    helper: bool


def strip_namespace(name: str) -> str:
    """``mixamorig:Hips`` → ``Hips``; ``rig|Hips`` → ``Hips``."""
    return re.split(r"[:|]", name)[-1]


def parse_name(name: str) -> ParsedName:
    """Split one joint name into side, token and kind (see the module docstring)."""
    helper = name.startswith("__")
    n = strip_namespace(name).strip().lstrip("_")
    n = _PREFIXES.sub("", n)
    n = re.sub(r"^[cC][._]", "", n)  # VRM's centre marker: J_Bip_C_Hips
    side = None
    m = _SIDE_WORD.search(n)
    if m:
        side = m.group(0).capitalize()
        n = n[: m.start()] + n[m.end():]
    else:
        for rx in (_SIDE_SUFFIX, _SIDE_PREFIX, _SIDE_PREFIX_CAMEL):
            m = rx.search(n)
            if m:
                side = "Left" if (m.group(1) or m.group(2)).lower() == "l" else "Right"
                n = n[: m.start()] + n[m.end():]
                break
        else:
            m = _SIDE_PREFIX_LOWER.match(n)
            if m:
                side = "Left" if m.group(1) == "l" else "Right"
                n = n[1:]
    token = re.sub(r"[^a-z0-9]", "", n.lower())
    token = re.sub(r"\d+$", "", token)
    if re.search(r"roll|twist|share|helper|nub|ik$|pole", token):
        helper = True
    token = re.sub(r"(?<=.)bend$", "", token)  # Daz Genesis: lShldrBend, lThighBend
    kind = _KINDS.get(token)
    if kind is None and token.endswith("end") and _KINDS.get(token[:-3]) == "head":
        kind = "headend"
    if side is not None and kind == "hips":  # pelvis.L: the pelvis branch of one leg
        kind = "hipbranch"
    if side is None and kind == "hip":  # Kinect "Hip", "Hip Center"
        kind = "hips"
    return ParsedName(side, token, kind, helper)


def _depths(parents: np.ndarray) -> np.ndarray:
    d = np.zeros(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        d[j] = d[p] + 1 if p >= 0 else 0
    return d


def _ancestors(parents: np.ndarray, j: int) -> list[int]:
    """j's ancestors from its parent up to the root."""
    out = []
    p = int(parents[j])
    while p >= 0:
        out.append(p)
        p = int(parents[p])
    return out


def is_ancestor(parents: np.ndarray, a: int, j: int) -> bool:
    """True when ``a`` is a strict ancestor of ``j``."""
    return a in _ancestors(parents, j)


def lowest_common_ancestor(parents: np.ndarray, joints: list[int]) -> int | None:
    """The deepest joint that is an ancestor-or-self of every joint in ``joints``."""
    if not joints:
        return None
    common = None
    for j in joints:
        chain = [j] + _ancestors(parents, j)
        common = chain if common is None else [a for a in common if a in set(chain)]
    return common[0] if common else None


def joint_roles(names: list[str], parents: np.ndarray) -> dict[str, int]:
    """Assign body roles to the joints of one skeleton by name and hierarchy.

    Returns role → joint index (a joint may hold two roles, e.g. Kinect v1's
    ``ShoulderCenter`` is both ``Chest`` and ``Neck``). Roles the skeleton lacks are absent.
    """
    parents = np.asarray(parents)
    parsed = [parse_name(n) for n in names]
    depth = _depths(parents)
    usable = [not p.helper for p in parsed]

    def pick(kinds, side=None, below=None, sided=True):
        """Shallowest usable joint of one of ``kinds`` (in preference order of priority,
        then depth), on ``side``, strictly below ``below`` when given."""
        best = None
        for j, p in enumerate(parsed):
            if not usable[j] or p.kind not in kinds:
                continue
            if sided and p.side != side:
                continue
            if below is not None and not is_ancestor(parents, below, j):
                continue
            key = (_PRIORITY.get(p.token, 0), int(depth[j]), j)
            if best is None or key < best[0]:
                best = (key, j)
        return None if best is None else best[1]

    def has_below(j, kinds, side):
        return any(usable[k] and parsed[k].kind in kinds and parsed[k].side == side
                   and is_ancestor(parents, j, k) for k in range(len(names)))

    roles: dict[str, int] = {}
    for s in SIDES:
        upper = pick({"upperarm"}, s)
        if upper is None:
            cands = [j for j, p in enumerate(parsed) if usable[j] and p.side == s
                     and p.kind == "shoulder" and has_below(j, {"forearm", "wrist", "hand"}, s)]
            upper = min(cands, key=lambda j: (depth[j], j)) if cands else None
        if upper is not None:
            roles[s + "UpperArm"] = upper
            collar = [a for a in _ancestors(parents, upper)
                      if usable[a] and parsed[a].side == s and parsed[a].kind == "collar"]
            collar = collar or [a for a in _ancestors(parents, upper)
                                if usable[a] and parsed[a].side == s
                                and parsed[a].kind == "shoulder"]
            if collar:
                roles[s + "Collar"] = min(collar, key=lambda j: (depth[j], j))
            lower = pick({"forearm"}, s, below=upper)
            if lower is not None:
                roles[s + "LowerArm"] = lower
            wrist = pick({"wrist"}, s, below=lower if lower is not None else upper)
            if wrist is None:
                wrist = pick({"hand"}, s, below=lower if lower is not None else upper)
            if wrist is not None:
                roles[s + "Wrist"] = wrist
                if parsed[wrist].kind == "wrist":
                    hand = pick({"hand"}, s, below=wrist)
                    if hand is not None:
                        roles[s + "Hand"] = hand
                tip = pick({"handtip"}, s, below=wrist)
                if tip is not None:
                    roles[s + "HandTip"] = tip
        thigh = pick({"upleg"}, s)
        if thigh is None:
            cands = [j for j, p in enumerate(parsed) if usable[j] and p.side == s
                     and p.kind == "hip" and has_below(j, {"knee", "ankle", "foot"}, s)]
            thigh = min(cands, key=lambda j: (depth[j], j)) if cands else None
        if thigh is not None:
            roles[s + "UpperLeg"] = thigh
            knee = pick({"knee"}, s, below=thigh)
            if knee is not None:
                roles[s + "LowerLeg"] = knee
            ankle = pick({"ankle"}, s, below=knee if knee is not None else thigh)
            if ankle is None:
                ankle = pick({"foot"}, s, below=knee if knee is not None else thigh)
            if ankle is not None:
                roles[s + "Ankle"] = ankle
                toe = pick({"toe"}, s, below=ankle)
                if toe is None and parsed[ankle].kind == "ankle":
                    toe = pick({"foot"}, s, below=ankle)
                if toe is not None:
                    roles[s + "Toe"] = toe

    arms = [roles.get(s + "UpperArm") for s in SIDES]
    arms = [a for a in arms if a is not None]
    # the neck/head outside the arms: the chest is where arms and neck part (a rig may
    # hang both arms from a "ShoulderGirdle" joint beside the neck)
    in_arm = {k for a in arms for k in range(len(names)) if k == a or is_ancestor(parents, a, k)}
    axial = [j for j in (pick({"neck"}, sided=False), pick({"head"}, sided=False))
             if j is not None and j not in in_arm]
    chest = None
    if len(arms) == 2:
        chest = lowest_common_ancestor(parents, arms + axial[:1])
        if chest in arms:
            chest = None
    elif len(arms) == 1:  # one arm only: the collar's parent, else the upper arm's parent
        c = roles.get(("Left" if "LeftUpperArm" in roles else "Right") + "Collar", arms[0])
        chest = int(parents[c]) if parents[c] >= 0 else None
    legs = [roles[s + "UpperLeg"] for s in SIDES if s + "UpperLeg" in roles]
    anchors = legs + ([chest] if chest is not None else [])
    hips = lowest_common_ancestor(parents, anchors) if len(anchors) >= 2 else None
    if hips is None or hips in legs:
        hips = pick({"hips"}, sided=False)
    if hips is None and len(names):
        hips = 0
    if hips is not None:
        roles["Hips"] = hips
    if chest is not None:
        roles["Chest"] = chest
    top = chest if chest is not None else hips
    neck = pick({"neck"}, sided=False)
    if neck is not None and top is not None and neck != top and not is_ancestor(parents, top, neck):
        neck = pick({"neck"}, sided=False, below=top)
    if neck is not None:
        roles["Neck"] = neck
    head = pick({"head"}, sided=False, below=neck if neck is not None else top)
    if head is None and neck is None:
        head = pick({"head"}, sided=False)
    if head is not None:
        roles["Head"] = head
        end = pick({"headend"}, sided=False, below=head)
        if end is not None:
            roles["HeadEnd"] = end
    return roles
