"""Joint naming families → body roles, including the LeftShoulder trap."""

import numpy as np
import pytest

from armature.retarget.names import joint_roles, parse_name


def _tree(spec: str):
    """'child<parent' pairs separated by spaces → (names, parents); the first is the root."""
    names, parents = [], []
    for item in spec.split():
        child, _, parent = item.partition("<")
        names.append(child)
        parents.append(names.index(parent) if parent else -1)
    return names, np.array(parents)


def _roles(spec):
    names, parents = _tree(spec)
    return {r: names[j] for r, j in joint_roles(names, parents).items()}


@pytest.mark.parametrize("name, side, token", [
    ("mixamorig:LeftForeArm", "Left", "forearm"),
    ("LeftForeArm", "Left", "forearm"),
    ("upperarm01.L", "Left", "upperarm"),
    ("SHOULDER_LEFT", "Left", "shoulder"),
    ("ElbowRight", "Right", "elbow"),
    ("LThumb", "Left", "thumb"),
    ("RHipJoint", "Right", "hipjoint"),
    ("lhand", "Left", "hand"),
    ("lowerback", None, "lowerback"),
    ("Root", None, "root"),
    ("J_Bip_L_UpperArm", "Left", "upperarm"),
    ("J_Bip_C_Hips", None, "hips"),
    ("Bip01 R Thigh", "Right", "thigh"),
    ("thigh_l", "Left", "thigh"),
    ("DEF-upper_arm.R", "Right", "upperarm"),
    ("UpArm_L", "Left", "uparm"),
])
def test_parse_name(name, side, token):
    p = parse_name(name)
    assert (p.side, p.token) == (side, token)


def test_helpers_and_twist_bones_are_never_mapped():
    assert parse_name("__UpLeg_L").helper
    assert parse_name("LeftForeArmRoll").helper
    assert not parse_name("LeftForeArm").helper


ARM = "LeftUpperArm LeftLowerArm LeftWrist RightUpperArm RightLowerArm RightWrist".split()
LEG = "LeftUpperLeg LeftLowerLeg LeftAnkle RightUpperLeg RightLowerLeg RightAnkle".split()


def test_leftshoulder_trap_motionbuilder_is_the_collar():
    r = _roles("Hips LHipJoint<Hips LeftUpLeg<LHipJoint LeftLeg<LeftUpLeg LeftFoot<LeftLeg "
               "LeftToeBase<LeftFoot RHipJoint<Hips RightUpLeg<RHipJoint RightLeg<RightUpLeg "
               "RightFoot<RightLeg LowerBack<Hips Spine<LowerBack Spine1<Spine Neck<Spine1 "
               "Head<Neck LeftShoulder<Spine1 LeftArm<LeftShoulder LeftForeArm<LeftArm "
               "LeftHand<LeftForeArm RightShoulder<Spine1 RightArm<RightShoulder "
               "RightForeArm<RightArm RightHand<RightForeArm")
    assert r["LeftCollar"] == "LeftShoulder" and r["LeftUpperArm"] == "LeftArm"
    assert r["LeftWrist"] == "LeftHand" and r["LeftAnkle"] == "LeftFoot"
    assert r["LeftUpperLeg"] == "LeftUpLeg" and r["LeftToe"] == "LeftToeBase"
    assert r["Chest"] == "Spine1" and r["Hips"] == "Hips" and r["Neck"] == "Neck"


def test_leftshoulder_trap_3dsmax_is_the_upper_arm():
    r = _roles("Hips LHipJoint<Hips LeftHip<LHipJoint LeftKnee<LeftHip LeftAnkle<LeftKnee "
               "RHipJoint<Hips RightHip<RHipJoint RightKnee<RightHip RightAnkle<RightKnee "
               "lowerback<Hips Chest<lowerback Chest2<Chest lowerneck<Chest2 Neck<lowerneck "
               "Head<Neck LeftCollar<Chest2 LeftShoulder<LeftCollar LeftElbow<LeftShoulder "
               "LeftWrist<LeftElbow lhand<LeftWrist RightCollar<Chest2 "
               "RightShoulder<RightCollar RightElbow<RightShoulder RightWrist<RightElbow")
    assert r["LeftCollar"] == "LeftCollar" and r["LeftUpperArm"] == "LeftShoulder"
    assert r["LeftWrist"] == "LeftWrist" and r["LeftHand"] == "lhand"
    assert r["LeftUpperLeg"] == "LeftHip" and r["Neck"] == "Neck" and r["Chest"] == "Chest2"


def test_canonical_and_kinect_made_bvh():
    r = _roles("Hips Spine<Hips Chest<Spine Neck<Chest Head<Neck Nose<Head "
               "LeftCollar<Chest LeftShoulder<LeftCollar LeftElbow<LeftShoulder "
               "LeftWrist<LeftElbow LeftHand<LeftWrist LeftHandTip<LeftHand LeftThumb<LeftWrist "
               "RightCollar<Chest RightShoulder<RightCollar RightElbow<RightShoulder "
               "RightWrist<RightElbow LeftHip<Hips LeftKnee<LeftHip LeftAnkle<LeftKnee "
               "LeftFoot<LeftAnkle RightHip<Hips RightKnee<RightHip RightAnkle<RightKnee")
    assert r["LeftUpperArm"] == "LeftShoulder" and r["LeftCollar"] == "LeftCollar"
    assert r["LeftHand"] == "LeftHand" and r["LeftHandTip"] == "LeftHandTip"
    assert r["LeftToe"] == "LeftFoot" and r["LeftAnkle"] == "LeftAnkle"
    assert r["Chest"] == "Chest" and r["Hips"] == "Hips"


@pytest.mark.parametrize("spec, expect", [
    # Kinect v1 raw names: the arms branch at ShoulderCenter, which is also the neck
    ("HipCenter Spine<HipCenter ShoulderCenter<Spine Head<ShoulderCenter "
     "ShoulderLeft<ShoulderCenter ElbowLeft<ShoulderLeft WristLeft<ElbowLeft HandLeft<WristLeft "
     "ShoulderRight<ShoulderCenter ElbowRight<ShoulderRight WristRight<ElbowRight "
     "HipLeft<HipCenter KneeLeft<HipLeft AnkleLeft<KneeLeft FootLeft<AnkleLeft "
     "HipRight<HipCenter KneeRight<HipRight AnkleRight<KneeRight",
     {"Hips": "HipCenter", "Chest": "ShoulderCenter", "Neck": "ShoulderCenter",
      "LeftUpperArm": "ShoulderLeft", "LeftWrist": "WristLeft", "LeftHand": "HandLeft",
      "LeftUpperLeg": "HipLeft", "LeftAnkle": "AnkleLeft", "LeftToe": "FootLeft"}),
    # Azure Kinect
    ("PELVIS SPINE_NAVEL<PELVIS SPINE_CHEST<SPINE_NAVEL NECK<SPINE_CHEST HEAD<NECK "
     "CLAVICLE_LEFT<SPINE_CHEST SHOULDER_LEFT<CLAVICLE_LEFT ELBOW_LEFT<SHOULDER_LEFT "
     "WRIST_LEFT<ELBOW_LEFT CLAVICLE_RIGHT<SPINE_CHEST SHOULDER_RIGHT<CLAVICLE_RIGHT "
     "ELBOW_RIGHT<SHOULDER_RIGHT WRIST_RIGHT<ELBOW_RIGHT HIP_LEFT<PELVIS KNEE_LEFT<HIP_LEFT "
     "ANKLE_LEFT<KNEE_LEFT HIP_RIGHT<PELVIS KNEE_RIGHT<HIP_RIGHT ANKLE_RIGHT<KNEE_RIGHT",
     {"Hips": "PELVIS", "Chest": "SPINE_CHEST", "Neck": "NECK", "LeftCollar": "CLAVICLE_LEFT",
      "LeftUpperArm": "SHOULDER_LEFT", "LeftUpperLeg": "HIP_LEFT"}),
    # Blender / rigify style .L/.R
    ("hips spine<hips chest<spine neck<chest head<neck shoulder.L<chest "
     "upper_arm.L<shoulder.L forearm.L<upper_arm.L hand.L<forearm.L shoulder.R<chest "
     "upper_arm.R<shoulder.R forearm.R<upper_arm.R hand.R<forearm.R thigh.L<hips shin.L<thigh.L "
     "foot.L<shin.L toe.L<foot.L thigh.R<hips shin.R<thigh.R foot.R<shin.R",
     {"LeftCollar": "shoulder.L", "LeftUpperArm": "upper_arm.L", "LeftLowerArm": "forearm.L",
      "LeftWrist": "hand.L", "LeftUpperLeg": "thigh.L", "LeftLowerLeg": "shin.L",
      "LeftAnkle": "foot.L", "LeftToe": "toe.L", "Chest": "chest"}),
    # Unreal _l/_r with a floor-level root above the pelvis
    ("root pelvis<root spine_01<pelvis spine_02<spine_01 neck_01<spine_02 head<neck_01 "
     "clavicle_l<spine_02 upperarm_l<clavicle_l lowerarm_l<upperarm_l hand_l<lowerarm_l "
     "clavicle_r<spine_02 upperarm_r<clavicle_r lowerarm_r<upperarm_r hand_r<lowerarm_r "
     "thigh_l<pelvis calf_l<thigh_l foot_l<calf_l ball_l<foot_l thigh_r<pelvis calf_r<thigh_r "
     "foot_r<calf_r",
     {"Hips": "pelvis", "Chest": "spine_02", "Neck": "neck_01", "LeftUpperArm": "upperarm_l",
      "LeftLowerLeg": "calf_l", "LeftToe": "ball_l"}),
    # Unity / VRM humanoid
    ("J_Bip_C_Hips J_Bip_C_Spine<J_Bip_C_Hips J_Bip_C_Chest<J_Bip_C_Spine "
     "J_Bip_C_UpperChest<J_Bip_C_Chest J_Bip_C_Neck<J_Bip_C_UpperChest J_Bip_C_Head<J_Bip_C_Neck "
     "J_Bip_L_Shoulder<J_Bip_C_UpperChest J_Bip_L_UpperArm<J_Bip_L_Shoulder "
     "J_Bip_L_LowerArm<J_Bip_L_UpperArm J_Bip_L_Hand<J_Bip_L_LowerArm "
     "J_Bip_R_Shoulder<J_Bip_C_UpperChest J_Bip_R_UpperArm<J_Bip_R_Shoulder "
     "J_Bip_R_LowerArm<J_Bip_R_UpperArm J_Bip_R_Hand<J_Bip_R_LowerArm "
     "J_Bip_L_UpperLeg<J_Bip_C_Hips J_Bip_L_LowerLeg<J_Bip_L_UpperLeg "
     "J_Bip_L_Foot<J_Bip_L_LowerLeg J_Bip_L_ToeBase<J_Bip_L_Foot "
     "J_Bip_R_UpperLeg<J_Bip_C_Hips J_Bip_R_LowerLeg<J_Bip_R_UpperLeg",
     {"Hips": "J_Bip_C_Hips", "Chest": "J_Bip_C_UpperChest", "LeftCollar": "J_Bip_L_Shoulder",
      "LeftUpperArm": "J_Bip_L_UpperArm", "LeftAnkle": "J_Bip_L_Foot"}),
    # old MakeHuman: Root carries the spine, a child "Hips" the legs, "__" helpers
    ("Root Spine1<Root Spine2<Spine1 Neck<Spine2 Head<Neck __Clavicle_L<Spine2 "
     "Clavicle_L<__Clavicle_L UpArm_L<Clavicle_L LoArm_L<UpArm_L Hand_L<LoArm_L "
     "__Clavicle_R<Spine2 Clavicle_R<__Clavicle_R UpArm_R<Clavicle_R LoArm_R<UpArm_R "
     "Hand_R<LoArm_R Hips<Root __UpLeg_L<Hips UpLeg_L<__UpLeg_L LoLeg_L<UpLeg_L "
     "Foot_L<LoLeg_L __UpLeg_R<Hips UpLeg_R<__UpLeg_R LoLeg_R<UpLeg_R Foot_R<LoLeg_R",
     {"Hips": "Root", "Chest": "Spine2", "LeftCollar": "Clavicle_L", "LeftUpperArm": "UpArm_L",
      "LeftWrist": "Hand_L", "LeftUpperLeg": "UpLeg_L", "LeftAnkle": "Foot_L"}),
])
def test_naming_families(spec, expect):
    r = _roles(spec)
    for role, name in expect.items():
        assert r.get(role) == name, (role, r)


def test_mixamo_with_and_without_prefix_agree():
    spec = ("Hips Spine<Hips Spine1<Spine Spine2<Spine1 Neck<Spine2 Head<Neck "
            "LeftShoulder<Spine2 LeftArm<LeftShoulder LeftForeArm<LeftArm LeftHand<LeftForeArm "
            "RightShoulder<Spine2 RightArm<RightShoulder RightForeArm<RightArm "
            "RightHand<RightForeArm LeftUpLeg<Hips LeftLeg<LeftUpLeg LeftFoot<LeftLeg "
            "RightUpLeg<Hips RightLeg<RightUpLeg RightFoot<RightLeg")
    plain = _roles(spec)
    prefixed = _roles(" ".join("<".join("mixamorig:" + n for n in item.split("<"))
                               for item in spec.split()))
    assert {k: "mixamorig:" + v for k, v in plain.items()} == prefixed
    assert plain["LeftUpperArm"] == "LeftArm" and plain["Chest"] == "Spine2"
    for role in ARM + LEG:
        assert role in plain


def test_arms_on_a_girdle_beside_the_neck():
    """Both arms hang from a 'ShoulderGirdle' joint that is a sibling of the neck: the chest
    is the joint the girdle and the neck share, and the neck is still found."""
    r = _roles("Hips Spine<Hips Chest<Spine Neck<Chest Head<Neck ShoulderGirdle<Chest "
               "LeftShoulder<ShoulderGirdle LeftElbow<LeftShoulder LeftWrist<LeftElbow "
               "RightShoulder<ShoulderGirdle RightElbow<RightShoulder RightWrist<RightElbow "
               "HipGirdle<Hips LeftHip<HipGirdle LeftKnee<LeftHip LeftAnkle<LeftKnee "
               "RightHip<HipGirdle RightKnee<RightHip RightAnkle<RightKnee")
    assert r["Chest"] == "Chest" and r["Neck"] == "Neck" and r["Hips"] == "Hips"
    assert r["LeftUpperArm"] == "LeftShoulder" and r["LeftUpperLeg"] == "LeftHip"


@pytest.mark.parametrize("name, side, token", [
    ("lShldrBend", "Left", "shldr"),
    ("rForearmBend", "Right", "forearm"),
    ("lThighBend", "Left", "thigh"),
    ("Character1_LeftUpLeg", "Left", "upleg"),
    ("Bip001 L Forearm", "Left", "forearm"),
    ("UpperArm.L", "Left", "upperarm"),
    ("LowerLeg_R", "Right", "lowerleg"),
])
def test_parse_more_families(name, side, token):
    p = parse_name(name)
    assert (p.side, p.token) == (side, token) and not p.helper


def test_daz_genesis_names():
    r = _roles("hip abdomenLower<hip abdomenUpper<abdomenLower chestLower<abdomenUpper "
               "chestUpper<chestLower neckLower<chestUpper neckUpper<neckLower head<neckUpper "
               "lCollar<chestUpper lShldrBend<lCollar lShldrTwist<lShldrBend "
               "lForearmBend<lShldrTwist lForearmTwist<lForearmBend lHand<lForearmTwist "
               "rCollar<chestUpper rShldrBend<rCollar rShldrTwist<rShldrBend "
               "rForearmBend<rShldrTwist rForearmTwist<rForearmBend rHand<rForearmTwist "
               "pelvis<hip lThighBend<pelvis lThighTwist<lThighBend lShin<lThighTwist "
               "lFoot<lShin rThighBend<pelvis rThighTwist<rThighBend rShin<rThighTwist "
               "rFoot<rShin")
    assert r["LeftCollar"] == "lCollar" and r["LeftUpperArm"] == "lShldrBend"
    assert r["LeftLowerArm"] == "lForearmBend" and r["LeftWrist"] == "lHand"
    assert r["LeftUpperLeg"] == "lThighBend" and r["LeftLowerLeg"] == "lShin"
    assert r["Hips"] == "hip" and r["Chest"] == "chestUpper" and r["Head"] == "head"
