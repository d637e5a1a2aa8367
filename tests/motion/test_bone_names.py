"""Detect Bone Map's name matching (:mod:`motionmae_core.motion.bone_names`, no bpy) on the naming conventions
of real rigs (issue 21): which bone of each rig stands for each of the shipped model's 21 joints.

Each rig is an indented outline of its bones; a line with ``{s}`` (``L``/``R``), ``{l}`` (``l``/``r``),
``{side}`` (``Left``/``Right``) or ``{lside}`` (``left``/``right``) stands, with the lines below it, for
both sides. :data:`CONVENTIONS` holds each rig with the bones expected for the joints (``-``: none);
:func:`mapping_table_row` compares the detected map with it, for these tests and for the table that
``tests/addon/bone_map_table.py`` prints.
"""

from __future__ import annotations

import pytest

from motionmae_core.motion import bone_names

JOINTS = bone_names.BANDAI_NAMCO_2_JOINTS
SIDE_FIELDS = {
    "L": {"s": "L", "l": "l", "side": "Left", "lside": "left"},
    "R": {"s": "R", "l": "r", "side": "Right", "lside": "right"},
}


def _expand_sides(lines: list[str]) -> list[str]:
    """Each line with a side placeholder, with the lines indented below it, once per side."""
    out, index = [], 0
    while index < len(lines):
        line = lines[index]
        indent = len(line) - len(line.lstrip())
        if "{" not in line:
            out.append(line)
            index += 1
            continue
        end = index + 1
        while end < len(lines) and len(lines[end]) - len(lines[end].lstrip()) > indent:
            end += 1
        for side in SIDE_FIELDS.values():
            out.extend(_expand_sides([block_line.format(**side) for block_line in lines[index:end]]))
        index = end
    return out


def outline(text: str) -> tuple[list[str], list[int]]:
    """(names, parents) of an indented outline of bones (two spaces a level)."""
    names, parents, stack = [], [], []
    for line in _expand_sides([line for line in text.splitlines() if line.strip()]):
        depth = (len(line) - len(line.lstrip())) // 2
        del stack[depth:]
        names.append(line.strip())
        parents.append(stack[-1] if stack else -1)
        stack.append(len(names) - 1)
    return names, parents


def expected(centre: str, arm: str, leg: str) -> dict[str, str | None]:
    """Joint -> bone: the centre's five bones (Hips .. Head), then the arm's and the leg's four with side
    placeholders (the model's joints' order); ``-`` for none."""
    bones = centre.split()
    bones += [bone for side in SIDE_FIELDS.values() for bone in arm.format(**side).split()]
    bones += [bone for side in SIDE_FIELDS.values() for bone in leg.format(**side).split()]
    return {joint: (None if bone == "-" else bone) for joint, bone in zip(JOINTS, bones, strict=True)}


def detected(names: list[str], parents: list[int]) -> tuple[dict[str, str | None], list[str]]:
    """Joint -> the name of the bone found for it or None, and the notes on bones left out."""
    bones, notes = bone_names.match_bones_with_notes(JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS, names, parents)
    return {
        joint: (names[bone] if bone is not None else None) for joint, bone in zip(JOINTS, bones, strict=True)
    }, notes


def mapping_table_row(rig: str, names, parents, want: dict[str, str | None]) -> tuple[str, str, str]:
    """(rig, "joints mapped / 21", the joints mapped otherwise than expected as "joint: found (want
    expected)", the joints rightly left without a bone, and the notes on bones left out)."""
    got, notes = detected(names, parents)
    problems = [
        f"{joint}: {got[joint] or '-'} (want {want[joint] or '-'})" for joint in JOINTS if got[joint] != want[joint]
    ]
    unmapped = [joint for joint in JOINTS if want[joint] is None and got[joint] is None]
    if unmapped:
        problems.append(f"rightly none for {', '.join(unmapped) if len(unmapped) < 8 else f'{len(unmapped)} joints'}")
    return rig, f"{sum(bone is not None for bone in got.values())} / 21", "; ".join(problems + notes) or "-"


MIXAMO = """
{p}Hips
  {p}Spine
    {p}Spine1
      {p}Spine2
        {p}Neck
          {p}Head
            {p}HeadTop_End
            {p}LeftEye
        {p}{side}Shoulder
          {p}{side}Arm
            {p}{side}ForeArm
              {p}{side}Hand
                {p}{side}HandIndex1
                  {p}{side}HandIndex2
                {p}{side}HandThumb1
  {p}{side}UpLeg
    {p}{side}Leg
      {p}{side}Foot
        {p}{side}ToeBase
          {p}{side}Toe_End
"""


def _mixamo(prefix):
    return outline(MIXAMO.replace("{p}", prefix)), expected(
        f"{prefix}Hips {prefix}Spine {prefix}Spine2 {prefix}Neck {prefix}Head",
        f"{prefix}{{side}}Shoulder {prefix}{{side}}Arm {prefix}{{side}}ForeArm {prefix}{{side}}Hand",
        f"{prefix}{{side}}UpLeg {prefix}{{side}}Leg {prefix}{{side}}Foot {prefix}{{side}}ToeBase",
    )


CONVENTIONS = {
    "Mixamo (mixamorig:)": _mixamo("mixamorig:"),
    "Mixamo (no prefix)": _mixamo(""),
    "CMU Daz-friendly": (
        outline("""
hip
  abdomen
    chest
      neck
        head
          leftEye
          rightEye
      {l}Collar
        {l}Shldr
          {l}ForeArm
            {l}Hand
              {l}Thumb1
              {l}Index1
  {l}Buttock
    {l}Thigh
      {l}Shin
        {l}Foot
"""),
        expected("hip abdomen chest neck head", "{l}Collar {l}Shldr {l}ForeArm {l}Hand", "{l}Thigh {l}Shin {l}Foot -"),
    ),
    "Daz Genesis 8": (
        outline("""
hip
  pelvis
    {l}ThighBend
      {l}ThighTwist
        {l}Shin
          {l}Foot
            {l}Metatarsals
              {l}Toe
                {l}BigToe
  abdomenLower
    abdomenUpper
      chestLower
        chestUpper
          {l}Collar
            {l}ShldrBend
              {l}ShldrTwist
                {l}ForearmBend
                  {l}ForearmTwist
                    {l}Hand
          neckLower
            neckUpper
              head
"""),
        expected(
            "hip abdomenLower chestUpper neckLower head",
            "{l}Collar {l}ShldrBend {l}ForearmBend {l}Hand",
            "{l}ThighBend {l}Shin {l}Foot {l}Toe",
        ),
    ),
    "CMU MotionBuilder": (
        outline("""
Hips
  {s}HipJoint
    {side}UpLeg
      {side}Leg
        {side}Foot
          {side}ToeBase
  LowerBack
    Spine
      Spine1
        Neck
          Neck1
            Head
        {side}Shoulder
          {side}Arm
            {side}ForeArm
              {side}Hand
                {side}FingerBase
                {s}Thumb
"""),
        expected(
            "Hips LowerBack Spine1 Neck Head",
            "{side}Shoulder {side}Arm {side}ForeArm {side}Hand",
            "{side}UpLeg {side}Leg {side}Foot {side}ToeBase",
        ),
    ),
    "CMU 3dsMax-friendly": (
        outline("""
Hips
  {s}HipJoint
    {side}Hip
      {side}Knee
        {side}Ankle
          {side}Toe
  LowerBack
    Spine
      Spine1
        Neck
          Neck1
            Head
        {side}Collar
          {side}Shoulder
            {side}Elbow
              {side}Wrist
                {l}hand
                {s}Thumb
"""),
        expected(
            "Hips LowerBack Spine1 Neck Head",
            "{side}Collar {side}Shoulder {side}Elbow {side}Wrist",
            "{side}Hip {side}Knee {side}Ankle {side}Toe",
        ),
    ),
    "Unreal mannequin (UE5)": (
        outline("""
root
  pelvis
    spine_01
      spine_02
        spine_03
          spine_04
            spine_05
              neck_01
                neck_02
                  head
              clavicle_{l}
                upperarm_{l}
                  upperarm_twist_01_{l}
                  upperarm_twist_02_{l}
                  upperarm_correctiveRoot_{l}
                  lowerarm_{l}
                    lowerarm_twist_01_{l}
                    hand_{l}
                      index_metacarpal_{l}
                        index_01_{l}
              clavicle_pec_{l}
    thigh_{l}
      thigh_twist_01_{l}
      thigh_twistCor_01_{l}
      calf_{l}
        calf_twist_01_{l}
        calf_knee_{l}
        foot_{l}
          ball_{l}
          ankle_fwd_{l}
  ik_foot_root
    ik_foot_{l}
  ik_hand_root
    ik_hand_gun
      ik_hand_{l}
  center_of_mass
  interaction
"""),
        expected(
            "pelvis spine_01 spine_05 neck_01 head",
            "clavicle_{l} upperarm_{l} lowerarm_{l} hand_{l}",
            "thigh_{l} calf_{l} foot_{l} ball_{l}",
        ),
    ),
    "Unreal mannequin (UE4)": (
        outline("""
root
  pelvis
    spine_01
      spine_02
        spine_03
          neck_01
            head
          clavicle_{l}
            upperarm_{l}
              lowerarm_{l}
                hand_{l}
                lowerarm_twist_01_{l}
              upperarm_twist_01_{l}
    thigh_{l}
      calf_{l}
        foot_{l}
          ball_{l}
        calf_twist_01_{l}
      thigh_twist_01_{l}
  ik_foot_root
    ik_foot_{l}
"""),
        expected(
            "pelvis spine_01 spine_03 neck_01 head",
            "clavicle_{l} upperarm_{l} lowerarm_{l} hand_{l}",
            "thigh_{l} calf_{l} foot_{l} ball_{l}",
        ),
    ),
    "SMPL": (
        outline("""
Pelvis
  {s}_Hip
    {s}_Knee
      {s}_Ankle
        {s}_Foot
  Spine1
    Spine2
      Spine3
        Neck
          Head
        {s}_Collar
          {s}_Shoulder
            {s}_Elbow
              {s}_Wrist
                {s}_Hand
"""),
        expected(
            "Pelvis Spine1 Spine3 Neck Head",
            "{s}_Collar {s}_Shoulder {s}_Elbow {s}_Wrist",
            "{s}_Hip {s}_Knee {s}_Ankle {s}_Foot",
        ),
    ),
    "SMPL-X": (
        outline("""
pelvis
  {lside}_hip
    {lside}_knee
      {lside}_ankle
        {lside}_foot
  spine1
    spine2
      spine3
        neck
          head
            jaw
            {lside}_eye_smplhf
        {lside}_collar
          {lside}_shoulder
            {lside}_elbow
              {lside}_wrist
                {lside}_index1
                  {lside}_index2
                {lside}_thumb1
"""),
        expected(
            "pelvis spine1 spine3 neck head",
            "{lside}_collar {lside}_shoulder {lside}_elbow {lside}_wrist",
            "{lside}_hip {lside}_knee {lside}_ankle {lside}_foot",
        ),
    ),
    "VRM / VRoid": (
        outline("""
Root
  J_Bip_C_Hips
    J_Bip_{s}_UpperLeg
      J_Bip_{s}_LowerLeg
        J_Bip_{s}_Foot
          J_Bip_{s}_ToeBase
            J_Bip_{s}_ToeBase_end
    J_Bip_C_Spine
      J_Bip_C_Chest
        J_Bip_C_UpperChest
          J_Sec_{s}_Bust1
            J_Sec_{s}_Bust2
          J_Bip_C_Neck
            J_Bip_C_Head
              J_Adj_{s}_FaceEye
              J_Sec_Hair1_01
          J_Bip_{s}_Shoulder
            J_Bip_{s}_UpperArm
              J_Bip_{s}_LowerArm
                J_Bip_{s}_Hand
                  J_Bip_{s}_Index1
"""),
        expected(
            "J_Bip_C_Hips J_Bip_C_Spine J_Bip_C_UpperChest J_Bip_C_Neck J_Bip_C_Head",
            "J_Bip_{s}_Shoulder J_Bip_{s}_UpperArm J_Bip_{s}_LowerArm J_Bip_{s}_Hand",
            "J_Bip_{s}_UpperLeg J_Bip_{s}_LowerLeg J_Bip_{s}_Foot J_Bip_{s}_ToeBase",
        ),
    ),
    "HumanIK": (
        outline("""
Character1_Hips
  Character1_Spine
    Character1_Spine1
      Character1_{side}Shoulder
        Character1_{side}Arm
          Character1_{side}ForeArm
            Character1_{side}Hand
            {s}_Radius_RIGMESH
          {s}_Humerus_RIGMESH
        {s}_Shoulder_RIGMESH
      Character1_Neck
        Character1_Head
        Neck_RIGMESH
      Torso_RIGMESH
    Spine_RIGMESH
  Character1_{side}UpLeg
    Character1_{side}Leg
      Character1_{side}Foot
        Character1_{side}ToeBase
        {s}_Foot_RIGMESH
      {s}_Tibia_RIGMESH
    {s}_Femur_RIGMESH
  Pelvis_RIGMESH
"""),
        expected(
            "Character1_Hips Character1_Spine Character1_Spine1 Character1_Neck Character1_Head",
            "Character1_{side}Shoulder Character1_{side}Arm Character1_{side}ForeArm Character1_{side}Hand",
            "Character1_{side}UpLeg Character1_{side}Leg Character1_{side}Foot Character1_{side}ToeBase",
        ),
    ),
    "CC3 / iClone": (
        outline("""
RL_BoneRoot
  CC_Base_Hip
    CC_Base_Pelvis
      CC_Base_{s}_Thigh
        CC_Base_{s}_Calf
          CC_Base_{s}_Foot
            CC_Base_{s}_ToeBaseShareBone
            CC_Base_{s}_ToeBase
              CC_Base_{s}_BigToe1
          CC_Base_{s}_CalfTwist01
          CC_Base_{s}_KneeShareBone
        CC_Base_{s}_ThighTwist01
    CC_Base_Waist
      CC_Base_Spine01
        CC_Base_Spine02
          CC_Base_NeckTwist01
            CC_Base_NeckTwist02
              CC_Base_Head
                CC_Base_FacialBone
          CC_Base_{s}_Clavicle
            CC_Base_{s}_Upperarm
              CC_Base_{s}_UpperarmTwist01
                CC_Base_{s}_UpperarmTwist02
              CC_Base_{s}_Forearm
                CC_Base_{s}_ForearmTwist01
                CC_Base_{s}_ElbowShareBone
                CC_Base_{s}_Hand
          CC_Base_{s}_RibsTwist
            CC_Base_{s}_Breast
"""),
        expected(
            "CC_Base_Hip CC_Base_Waist CC_Base_Spine02 CC_Base_NeckTwist01 CC_Base_Head",
            "CC_Base_{s}_Clavicle CC_Base_{s}_Upperarm CC_Base_{s}_Forearm CC_Base_{s}_Hand",
            "CC_Base_{s}_Thigh CC_Base_{s}_Calf CC_Base_{s}_Foot CC_Base_{s}_ToeBase",
        ),
    ),
    "Quaternius": (
        outline("""
Root
  Hips
    Abdomen
      Torso
        Neck
          Head
        Shoulder.{s}
          UpperArm.{s}
            LowerArm.{s}
              Wrist.{s}
                Thumb1.{s}
    UpperLeg.{s}
      LowerLeg.{s}
        Foot.{s}
          Toes.{s}
"""),
        expected(
            "Hips Abdomen Torso Neck Head",
            "Shoulder.{s} UpperArm.{s} LowerArm.{s} Wrist.{s}",
            "UpperLeg.{s} LowerLeg.{s} Foot.{s} Toes.{s}",
        ),
    ),
    # the feet hang from the root (IK-style), the legs from "Body" next to "Hips": the feet cannot follow the shins
    "Quaternius, IK feet": (
        outline("""
Root
  Body
    Hips
      Abdomen
        Torso
          Chest
            Neck
              Head
            Shoulder.{s}
              UpperArm.{s}
                LowerArm.{s}
                  Hand.{s}
    UpperLeg.{s}
      LowerLeg.{s}
  Foot.{s}
  PT.{s}
"""),
        expected(
            "Body Abdomen Chest Neck Head",
            "Shoulder.{s} UpperArm.{s} LowerArm.{s} Hand.{s}",
            "UpperLeg.{s} LowerLeg.{s} - -",
        ),
    ),
    "Rigify metarig": (
        outline("""
spine
  spine.001
    spine.002
      spine.003
        spine.004
          spine.005
            spine.006
              face
                nose
                jaw
                ear.{s}
        shoulder.{s}
          upper_arm.{s}
            forearm.{s}
              hand.{s}
                palm.01.{s}
                  f_index.01.{s}
        breast.{s}
  pelvis.{s}
  thigh.{s}
    shin.{s}
      foot.{s}
        toe.{s}
        heel.02.{s}
"""),
        expected(
            "spine spine.001 spine.003 spine.004 spine.006",
            "shoulder.{s} upper_arm.{s} forearm.{s} hand.{s}",
            "thigh.{s} shin.{s} foot.{s} toe.{s}",
        ),
    ),
    # as bpy.ops.pose.rigify_generate() parents them: deform bones hang from ORG- bones, among MCH- bones
    # and controls of the parts' own names
    "Rigify generated": (
        outline("""
root
  DEF-spine
    DEF-spine.001
      DEF-spine.002
        DEF-spine.003
          DEF-spine.004
            DEF-spine.005
              DEF-spine.006
  MCH-torso.parent
    torso
      hips
      chest
      MCH-spine.001
        spine_fk.001
          MCH-spine
            spine_fk
              tweak_spine
                ORG-spine
                  DEF-thigh.{s}
                    DEF-thigh.{s}.001
                      DEF-shin.{s}
                        DEF-shin.{s}.001
                          DEF-foot.{s}
                            DEF-toe.{s}
                  ORG-thigh.{s}
                    ORG-shin.{s}
                      ORG-foot.{s}
                        ORG-toe.{s}
                  ORG-pelvis.{s}
                    DEF-pelvis.{s}
                  thigh_parent.{s}
                    thigh_fk.{s}
                      shin_fk.{s}
                        foot_fk.{s}
                          toe_fk.{s}
      MCH-spine.002
        spine_fk.002
          MCH-spine.003
            spine_fk.003
              tweak_spine.003
                ORG-spine.003
                  ORG-shoulder.{s}
                    DEF-shoulder.{s}
                    shoulder.{s}
                    DEF-upper_arm.{s}
                      DEF-upper_arm.{s}.001
                        DEF-forearm.{s}
                          DEF-forearm.{s}.001
                            DEF-hand.{s}
                              DEF-palm.01.{s}
                    ORG-upper_arm.{s}
                      ORG-forearm.{s}
                        ORG-hand.{s}
                    upper_arm_parent.{s}
                      upper_arm_fk.{s}
                        forearm_fk.{s}
                          hand_fk.{s}
                  neck
                    head
                  ORG-spine.004
                    ORG-spine.005
                      ORG-spine.006
                        ORG-face
                          DEF-jaw
                          DEF-nose
    foot_ik.{s}
      foot_heel_ik.{s}
      toe_ik.{s}
    hand_ik.{s}
    upper_arm_ik_target.{s}
"""),
        expected(
            "DEF-spine DEF-spine.001 DEF-spine.003 DEF-spine.004 DEF-spine.006",
            "DEF-shoulder.{s} DEF-upper_arm.{s} DEF-forearm.{s} DEF-hand.{s}",
            "DEF-thigh.{s} DEF-shin.{s} DEF-foot.{s} DEF-toe.{s}",
        ),
    ),
    # the generated rig's deform bones alone, the others deleted: the legs lose their parent ORG-spine
    "Rigify deform-only copy, legs as roots": (
        outline("""
DEF-spine
  DEF-spine.001
    DEF-spine.002
      DEF-spine.003
        DEF-spine.004
          DEF-spine.005
            DEF-spine.006
        DEF-shoulder.{s}
          DEF-upper_arm.{s}
            DEF-upper_arm.{s}.001
              DEF-forearm.{s}
                DEF-forearm.{s}.001
                  DEF-hand.{s}
DEF-thigh.{s}
  DEF-thigh.{s}.001
    DEF-shin.{s}
      DEF-shin.{s}.001
        DEF-foot.{s}
          DEF-toe.{s}
"""),
        expected(
            "DEF-spine DEF-spine.001 DEF-spine.003 DEF-spine.004 DEF-spine.006",
            "DEF-shoulder.{s} DEF-upper_arm.{s} DEF-forearm.{s} DEF-hand.{s}",
            "- - - -",
        ),
    ),
}


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_naming_conventions_map_onto_the_model_joints(convention):
    (names, parents), want = CONVENTIONS[convention]
    assert detected(names, parents)[0] == want


def test_the_models_own_names_map_onto_themselves():
    names, parents = list(JOINTS), list(bone_names.BANDAI_NAMCO_2_PARENTS)
    assert detected(names, parents) == ({joint: joint for joint in JOINTS}, [])


def test_names_of_limb_bones():
    parts = {
        "lShldr": ("upper_arm",),  # CMU Daz-friendly: lCollar, lShldr, lForeArm
        "rShldrBend": ("upper_arm",),  # Daz Genesis
        "Character1_LeftUpLeg": ("thigh",),
        "CC_Base_L_Thigh": ("thigh",),
        "J_Bip_R_LowerArm": ("forearm",),
        "left_ankle": ("foot",),
        "L_Foot": ("foot", "toe"),  # SMPL's toes, below L_Ankle
        "LeftShoulder": ("shoulder", "upper_arm"),  # CMU 3ds Max's upper arm, below LeftCollar
        "ball_r": ("toe",),
        "Palm.L": ("hand",),
    }
    for name, want in parts.items():
        assert bone_names.limb_parts(name)[0] == want, name
    helpers = ("L_Shoulder_RIGMESH", "CC_Base_L_UpperarmTwist01", "CC_Base_L_ToeBaseShareBone", "upperarm_twist_01_l",
               "thigh_twistCor_01_l", "ik_foot_l", "ORG-thigh.L", "MCH-shin_ik.L", "thigh_fk.L", "PoleTarget.L",
               "LeftToe_End", "lhand", "J_Sec_L_Bust1", "calf_knee_l")  # fmt: skip
    for name in helpers:
        assert bone_names.limb_parts(name) is None, name


def test_twist_segments_and_rigify_controls_take_no_joint():
    (names, parents), _ = CONVENTIONS["Rigify generated"]
    got = set(detected(names, parents)[0].values())
    assert all(bone.startswith("DEF-") for bone in got)
    assert not [bone for bone in got if bone.endswith(".001") and not bone.startswith("DEF-spine")]


def test_the_rigify_metarigs_head_is_the_top_of_the_spine_not_the_face():
    (names, parents), _ = CONVENTIONS["Rigify metarig"]
    assert detected(names, parents)[0]["Head"] == "spine.006"


def test_humanik_mesh_helpers_without_their_suffix_take_no_joint():
    """One HumanIK file of rigs-dev names its mesh helpers L_Shoulder, L_Foot ... next to the joints."""
    (names, parents), want = CONVENTIONS["HumanIK"]
    names = [name.removesuffix("_RIGMESH") for name in names]
    assert detected(names, parents)[0] == want


def test_bones_in_separate_trees_are_left_out_with_a_note():
    """A Rigify deform-only copy: the legs (and here the arms too) lost their parent; no StopIteration."""
    (names, parents), _ = CONVENTIONS["Rigify deform-only copy, legs as roots"]
    got, notes = detected(names, parents)
    assert notes == [
        "bone 'DEF-thigh.L' (UpperLeg_L) is in a bone tree apart from 'DEF-spine' (Hips)",
        "bone 'DEF-thigh.R' (UpperLeg_R) is in a bone tree apart from 'DEF-spine' (Hips)",
    ]
    assert bone_names.missing_core_joints(JOINTS, bone_names.BANDAI_NAMCO_2_PARENTS, list(got.values())) == [
        "UpperLeg_L", "LowerLeg_L", "UpperLeg_R", "LowerLeg_R",
    ]  # fmt: skip
    roots = [index for index, parent in enumerate(parents) if parent < 0 or names[parent] == "DEF-spine.003"]
    every_limb_a_root = [-1 if index in roots else parent for index, parent in enumerate(parents)]
    got, notes = detected(names, every_limb_a_root)
    assert {joint for joint, bone in got.items() if bone} == {"Hips"}
    assert len(notes) == 4 and all("is in a bone tree apart from 'DEF-spine' (Hips)" in note for note in notes)


def test_ik_feet_on_the_root_are_left_out_with_a_note():
    (names, parents), _ = CONVENTIONS["Quaternius, IK feet"]
    assert detected(names, parents)[1] == [
        "bone 'Foot.L' does not hang from 'LowerLeg.L'",
        "bone 'Foot.R' does not hang from 'LowerLeg.R'",
    ]


def test_no_bone_is_mapped_against_the_hierarchy():
    """A bone of exactly a joint's name is taken only where it hangs from the bone of the joint above."""
    names, parents = outline("""
Hips
  Spine
    Chest
      Neck
        Head
      Shoulder_{s}
        UpperArm_{s}
          LowerArm_{s}
            Hand_{s}
  UpperLeg_{s}
    LowerLeg_{s}
Foot_{s}
  Toes_{s}
""")
    got, notes = detected(names, parents)
    assert got["Foot_L"] is None and got["Toes_L"] is None and got["LowerLeg_L"] == "LowerLeg_L"
    assert notes == [
        "bone 'Foot_L' is in a bone tree apart from 'LowerLeg_L'",
        "bone 'Foot_R' is in a bone tree apart from 'LowerLeg_R'",
    ]
