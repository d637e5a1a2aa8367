"""Which bone is which body part, from bone names and the hierarchy (pure Python, runs inside Blender).

Humanoid rigs name the same body parts in many ways: the model's own BVH
joints (``UpperLeg_L``), Mixamo (``mixamorig:LeftUpLeg``), Rigify
(``thigh.L``; generated: ``DEF-thigh.L``, ``DEF-thigh.L.001``), Unreal
(``thigh_l``, ``calf_l``, ``ball_l``), HumanIK (``Character1_LeftUpLeg``),
CC3 (``CC_Base_L_Thigh``), VRM (``J_Bip_L_UpperLeg``), SMPL (``L_Hip``,
``L_Knee``), CMU BVH (``LeftUpLeg`` under ``LHipJoint``; ``LeftHip`` in the
3ds Max release; ``lThigh``, ``lShldr`` in the Daz one), Quaternius
(``UpperLeg.L``). A name is split into words, its side (``L``/``Left``/``l``
...) and numbers are taken out, words that only tag a name (``DEF``,
``Bip01``, Daz's ``Bend``) dropped and the longest run of its last words
looked up in :data:`LIMB_WORDS`: ``Character1_LeftUpLeg`` -> ``upleg``,
``CC_Base_L_Thigh`` -> ``thigh``. Names with a word of :data:`HELPER_WORDS`
(twist segments, IK/FK controls, Rigify's ``ORG-``/``MCH-``, HumanIK's
``*_RIGMESH``, CC3's ``*ShareBone``, end sites) are no body part.

Each arm and leg is read from its top down: a part is the topmost bone
below the part above it whose name can mean it. A name can mean more than
one part, and the bone above takes the first: ``Shoulder`` is the clavicle
in Mixamo but the upper arm below a ``Collar`` (CMU 3ds Max, SMPL);
``Foot`` is the foot but the toes below an ``Ankle`` (SMPL); a ``Hand``
below a ``Wrist`` is none. Twist segments (``DEF-upper_arm.L.001``) are
below their part's first segment and mean nothing else, so they stay out.
A part whose bone does not hang from the part above it (Quaternius's IK
feet on the root bone) is left out.

The body's centre is read from the hierarchy, one rule for every rig:

- hips: the lowest bone that both thighs and the chest hang from (Mixamo's
  ``Hips``, Rigify's ``spine``, CC3's ``CC_Base_Hip`` above
  ``CC_Base_Pelvis`` and ``CC_Base_Waist``, Quaternius's ``Body`` above
  ``Hips`` and the legs); without legs in the chest's bone tree, the bone
  named hips or pelvis below the chest, else the lowest one; with neither
  (every limb in a bone tree of its own), the bone named hips, pelvis or
  spine;
- chest: the lowest bone both arms hang from (Mixamo's ``Spine2``, Rigify's
  ``spine.003``, CMU's ``Spine1``, Unreal's ``spine_05``);
- spine: the first bone above the hips towards the chest, passing bones
  named hips or pelvis (Mixamo's ``Spine``, CMU's ``LowerBack``, CC3's
  ``CC_Base_Waist``, Quaternius's ``Abdomen``); bones between it and the
  chest stand for no joint;
- head: the lowest bone named head above the chest, else the top of the
  chain of unsided bones above it, face bones aside (Rigify's
  ``spine.006``, not ``face``);
- neck: the first bone between chest and head (Unreal's ``neck_01``,
  CC3's ``CC_Base_NeckTwist01``).

A rig with Rigify deform bones (``DEF-``) is read on those alone, each
hanging from the deform bone of its nearest ``ORG-`` ancestor (a generated
Rigify rig parents ``DEF-thigh.L`` to ``ORG-spine``), wherever that finds no
fewer parts than the whole rig.

:func:`match_bones` applies this to both sides, a model's skeleton and an
armature, and pairs up joints and bones that are the same body part;
joints left over take a bone of exactly their name. A pairing that goes
against the hierarchy (a joint's bone not below the bone of the joint it
hangs from) is dropped, with a note why (:func:`match_bones_with_notes`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

# the joints of the shipped model's skeleton (Bandai-Namco-2's), for a bone map made before a model is loaded
BANDAI_NAMCO_2_JOINTS = (
    "Hips", "Spine", "Chest", "Neck", "Head",
    "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L", "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R",
    "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R",
)  # fmt: skip
BANDAI_NAMCO_2_PARENTS = (-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)

SIDES = ("L", "R")
ARM = ("shoulder", "upper_arm", "forearm", "hand")
LEG = ("thigh", "shin", "foot", "toe")
CENTRE = ("hips", "spine", "chest", "neck", "head")
PARTS = CENTRE + tuple(f"{part}.{side}" for side in SIDES for part in ARM + LEG)
# without these a fill cannot see the body move; "spine" is satisfied by a chest as well
CORE_PARTS = ("hips", "spine") + tuple(
    f"{part}.{side}" for side in SIDES for part in ("upper_arm", "forearm", "thigh", "shin")
)

# a limb bone's last words run together -> the body parts it can be, the likelier first (see the module's doc)
LIMB_WORDS = {
    "shoulder": ("shoulder", "upper_arm"),
    **dict.fromkeys(("clavicle", "clav", "collar", "collarbone"), ("shoulder",)),
    **dict.fromkeys(("arm", "upperarm", "uparm", "humerus", "shldr"), ("upper_arm",)),
    **dict.fromkeys(("forearm", "lowerarm", "lowarm", "elbow"), ("forearm",)),
    **dict.fromkeys(("hand", "wrist", "palm"), ("hand",)),
    **dict.fromkeys(("thigh", "upleg", "upperleg", "hip", "femur"), ("thigh",)),
    **dict.fromkeys(("leg", "lowerleg", "lowleg", "shin", "calf", "knee"), ("shin",)),
    "foot": ("foot", "toe"),
    "ankle": ("foot",),
    **dict.fromkeys(("toe", "toes", "toebase", "ball"), ("toe",)),
}
SIDE_WORDS = {"l": "L", "left": "L", "r": "R", "right": "R"}
# words that only tag a name: Rigify's deform prefix, 3ds Max's biped, Daz's main segment of a limb (lShldrBend)
TAG_WORDS = {"def", "bip", "bend"}
# words of bones that are not a body part's own: controls, helpers, twist segments, end markers
HELPER_WORDS = {
    "org", "mch", "ctrl", "ctl", "wgt", "vis", "ik", "fk", "tweak", "pole", "target", "twist", "roll",
    "end", "top", "site", "nub", "tip", "helper", "socket", "root", "joint", "null", "dummy",
    "rigmesh", "share", "corrective", "cor", "parent", "offset", "control",
}  # fmt: skip
# unsided bones above the neck that are not the head's chain (Rigify's metarig hangs "face" from spine.006)
NOT_SPINE_WORDS = {"face", "jaw", "eye", "eyes", "hair", "tongue", "teeth", "nose", "chin", "brow", "lip", "weapon"}
HIPS_WORDS = {"hips", "hip", "pelvis"}
_WORD = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_DEFORM_PREFIX = re.compile(r"DEF[-_.]")
_RIGIFY_PREFIX = re.compile(r"(DEF|ORG|MCH)[-_.]")


def split_name(name: str) -> tuple[list[str], str | None, int]:
    """A bone name -> (its words in lower case, without side or numbers; its side or None; its number).

    ``mixamorig:LeftUpLeg`` -> (["up", "leg"], "L", 0); ``DEF-thigh.L.001`` ->
    (["def", "thigh"], "L", 1); the namespace before ``:`` or ``|`` is dropped.
    """
    words = [word.lower() for word in _WORD.findall(re.split(r"[:|]", name)[-1])]
    sides = {SIDE_WORDS[word] for word in words if word in SIDE_WORDS}
    numbers = [int(word) for word in words if word.isdigit()]
    rest = [word for word in words if word not in SIDE_WORDS and not word.isdigit()]
    return rest, (sides.pop() if len(sides) == 1 else None), (numbers[-1] if numbers else 0)


def _last_words_in(words: list[str], table) -> str | None:
    """The longest run of the last words that ``table`` knows, run together (``character up leg`` -> upleg),
    where no word before it is in ``table`` too (``calf knee``: Unreal's corrective bone below the calf)."""
    for start in range(len(words)):
        if "".join(words[start:]) in table:
            return None if table.keys() & set(words[:start]) else "".join(words[start:])
    return None


def limb_parts(name: str) -> tuple[tuple[str, ...], str, int] | None:
    """(the parts it can be, side, number) of a limb bone's name, e.g. (("thigh",), "L", 1) for
    ``DEF-thigh.L.001``; None for a bone of no side, a helper or a name of no limb."""
    words, side, number = split_name(name)
    words = [word for word in words if word not in TAG_WORDS]
    if side is None or not words or HELPER_WORDS.intersection(words):
        return None
    key = _last_words_in(words, LIMB_WORDS)
    return (LIMB_WORDS[key], side, number) if key else None


def limb_part(name: str) -> tuple[str, str, int] | None:
    """(part, side, number) of a limb bone's name, e.g. ("thigh", "L", 1) for ``DEF-thigh.L.001``; else None."""
    found = limb_parts(name)
    return (found[0][0], found[1], found[2]) if found else None


def _centre_words(name: str) -> list[str] | None:
    """The words of an unsided bone that is no helper, without tags; None for other bones."""
    words, side, _ = split_name(name)
    if side is not None or HELPER_WORDS.intersection(words):
        return None
    return [word for word in words if word not in TAG_WORDS]


def _is_head(name: str) -> bool:
    words = _centre_words(name)
    return bool(words) and words[-1] == "head"


def _is_hips(name: str) -> bool:
    words = _centre_words(name)
    return bool(words) and words[-1] in HIPS_WORDS


def _is_spine_chain(name: str) -> bool:
    words = _centre_words(name)
    return words is not None and not NOT_SPINE_WORDS.intersection(words)


class _Tree:
    """A bone hierarchy; parents may come in any order and there may be several roots."""

    def __init__(self, parents: Sequence[int]):
        self.parents = list(parents)
        self.children = [[] for _ in self.parents]
        for index, parent in enumerate(self.parents):
            if parent >= 0:
                self.children[parent].append(index)
        self.depth = [len(self.path_up(index)) - 1 for index in range(len(self.parents))]

    def path_up(self, index: int) -> list[int]:
        """``index`` and its ancestors, bottom up."""
        path = []
        while index >= 0:
            path.append(index)
            index = self.parents[index]
        return path

    def is_below(self, index: int, ancestor: int) -> bool:
        return ancestor in self.path_up(index)[1:]

    def common_ancestor(self, *indices: int) -> int | None:
        """The lowest bone that all of ``indices`` are (or are below); None when they are in separate trees."""
        shared = set(self.path_up(indices[0]))
        for index in indices[1:]:
            shared.intersection_update(self.path_up(index))
        return next((index for index in self.path_up(indices[0]) if index in shared), None)

    def between(self, top: int, bottom: int) -> list[int]:
        """The bones strictly between ``top`` and ``bottom`` (which is below it), top down."""
        path = self.path_up(bottom)
        return path[1 : path.index(top)][::-1]


def deform_bones(names: Sequence[str], parents: Sequence[int]) -> tuple[list[int], list[int]]:
    """Rigify's deform bones (``DEF-``) and, per one, the index (into that list) of the deform bone it
    hangs from: its nearest ancestor that is a deform bone or has one of its own name (``ORG-spine`` ->
    ``DEF-spine``), or -1."""
    deform = [index for index, name in enumerate(names) if _DEFORM_PREFIX.match(name)]
    position = {index: i for i, index in enumerate(deform)}
    by_base = {_RIGIFY_PREFIX.sub("", names[index], count=1): index for index in deform}
    deform_parents = []
    for index in deform:
        parent, ancestor = -1, parents[index]
        while ancestor >= 0:
            counterpart = ancestor if ancestor in position else by_base.get(_RIGIFY_PREFIX.sub("", names[ancestor], 1))
            if counterpart is not None and counterpart != index:
                parent = position[counterpart]
                break
            ancestor = parents[ancestor]
        deform_parents.append(parent)
    return deform, deform_parents


def body_parts(names: Sequence[str], parents: Sequence[int]) -> dict[str, int]:
    """Which of the bones (names, parents: index of each one's parent or -1) is which body part of
    :data:`PARTS`; parts not found are left out."""
    return _read_rig(names, parents)[0]


def _read_rig(names: Sequence[str], parents: Sequence[int]) -> tuple[dict[str, int], list[int], list[str]]:
    """(:func:`body_parts`, the parents it read them with: the rig's own, or those of its deform bones;
    notes on limb bones left out for where they hang)."""
    parts, notes = _body_parts(names, _Tree(parents))
    deform, deform_parents = deform_bones(names, parents)
    if deform:
        deform_parts, deform_notes = _body_parts([names[index] for index in deform], _Tree(deform_parents))
        if len(deform_parts) >= len(parts):
            hierarchy = [-1] * len(names)
            for index, parent in zip(deform, deform_parents, strict=True):
                hierarchy[index] = deform[parent] if parent >= 0 else -1
            return {part: deform[bone] for part, bone in deform_parts.items()}, hierarchy, deform_notes
    return parts, list(parents), notes


def _body_parts(names: Sequence[str], tree: _Tree) -> tuple[dict[str, int], list[str]]:
    parts, notes = _limbs(names, tree)
    arms = [parts.get(f"{_first(parts, ARM, side)}.{side}") for side in SIDES]
    legs = [parts.get(f"{_first(parts, LEG, side)}.{side}") for side in SIDES]
    chest = tree.common_ancestor(*arms) if None not in arms else None
    hips = None
    if None not in legs:
        hips = tree.common_ancestor(*legs, *([chest] if chest is not None else []))
    if hips is None:
        hips = _bottom_of_spine(names, tree, chest) if chest is not None else _hips_by_name(names, tree)
    if hips is not None:
        parts["hips"] = hips
    if chest is not None and chest != hips:
        parts["chest"] = chest
        if hips is not None:
            spine = tree.between(hips, chest) if tree.is_below(chest, hips) else []
            if spine:
                parts["spine"] = next((bone for bone in spine if not _is_hips(names[bone])), spine[0])
        head = _find_head(names, tree, chest, set(parts.values()))
        if head is not None:
            parts["head"] = head
            neck = tree.between(chest, head)
            if neck:
                parts["neck"] = neck[0]
    return parts, notes


def _limbs(names: Sequence[str], tree: _Tree) -> tuple[dict[str, int], list[str]]:
    """Each arm and leg from the top down: a part's bone is the topmost one below the part above whose name
    can mean it; a core part that is missing takes the bone above when that one's name can mean it too
    (a ``Shoulder`` above an ``Elbow``, with no collar: the upper arm). Also returns notes on bones named
    as a part that do not hang from the part above (IK feet on the root bone)."""
    labels = [limb_parts(name) for name in names]
    parts: dict[str, int] = {}
    notes, strayed = [], set()
    for side in SIDES:
        for chain in (ARM, LEG):
            above, used = None, set()
            for part in chain:
                named = [
                    index
                    for index, label in enumerate(labels)
                    if label is not None and label[1] == side and part in label[0] and index not in used
                ]
                candidates = [index for index in named if above is None or tree.is_below(index, above)]
                strays = [index for index in named if index not in candidates and labels[index][0][0] == part]
                if strays and not candidates:
                    # the rest of the limb hangs from the stray bone, if at all: leave it out too
                    notes.append(f"bone '{names[strays[0]]}' {_hangs_apart(tree, strays[0], above)} '{names[above]}'")
                    strayed.add(f"{part}.{side}")
                    break
                if candidates:
                    # the topmost: the first segment of a part split in several (Rigify's DEF-thigh.L,
                    # DEF-thigh.L.001); of two side by side, the one whose name means the part first
                    # (HumanIK's Character1_LeftArm, not the mesh helper L_Shoulder next to it)
                    above = min(
                        candidates,
                        key=lambda index: (tree.depth[index], labels[index][0][0] != part, labels[index][2], index),
                    )
                    parts[f"{part}.{side}"] = above
                    used.add(above)
            for upper, part in zip(chain, chain[1:], strict=False):
                key, upper_key = f"{part}.{side}", f"{upper}.{side}"
                can_move = key in CORE_PARTS and key not in parts and key not in strayed and upper_key in parts
                if can_move and part in labels[parts[upper_key]][0]:
                    parts[key] = parts.pop(upper_key)
    return parts, notes


def _hangs_apart(tree: _Tree, bone: int, above: int) -> str:
    """How ``bone`` fails to hang from ``above``, for a note."""
    in_another_tree = tree.path_up(bone)[-1] != tree.path_up(above)[-1]
    return "is in a bone tree apart from" if in_another_tree else "does not hang from"


def _first(parts: dict[str, int], chain: tuple[str, ...], side: str) -> str | None:
    """The first part of a limb that was found (the thigh, else the shin, ...)."""
    return next((part for part in chain if f"{part}.{side}" in parts), None)


def _bottom_of_spine(names, tree: _Tree, chest: int) -> int | None:
    """The hips of a rig whose legs do not hang with the chest: the bone named hips or pelvis below the
    chest, else the lowest of its ancestors that is no helper."""
    below = [index for index in tree.path_up(chest)[1:] if _centre_words(names[index]) is not None]
    return next((index for index in below if _is_hips(names[index])), below[-1] if below else None)


def _hips_by_name(names, tree: _Tree) -> int | None:
    """The hips of a rig whose arms and legs are each in a bone tree of their own: the topmost bone named
    hips or pelvis, else named spine (Rigify's spine chain starts at the hips)."""
    for is_hips in (_is_hips, lambda name: _centre_words(name) == ["spine"]):
        named = [index for index, name in enumerate(names) if is_hips(name)]
        if named:
            return min(named, key=lambda index: (tree.depth[index], index))
    return None


def _find_head(names, tree: _Tree, chest: int, taken: set[int]) -> int | None:
    """The bone named head above the chest, else the top of the chain of unsided bones above it."""
    named = [index for index, name in enumerate(names) if _is_head(name) and tree.is_below(index, chest)]
    if named:
        return min(named, key=lambda index: tree.depth[index])
    top = chest
    while True:
        central = [child for child in tree.children[top] if child not in taken and _is_spine_chain(names[child])]
        if len(central) != 1:
            return top if top != chest else None
        top = central[0]


def match_bones(
    joint_names: Sequence[str], joint_parents: Sequence[int], bone_names: Sequence[str], bone_parents: Sequence[int]
) -> list[int | None]:
    """Per joint of a skeleton, the index of the bone of an armature that is the same body part, or None
    (:func:`match_bones_with_notes` without the notes)."""
    return match_bones_with_notes(joint_names, joint_parents, bone_names, bone_parents)[0]


def match_bones_with_notes(
    joint_names: Sequence[str], joint_parents: Sequence[int], bone_names: Sequence[str], bone_parents: Sequence[int]
) -> tuple[list[int | None], list[str]]:
    """(per joint, the index of the bone that is the same body part or None; notes on bones found by name
    that had to be left out).

    Body parts found on both sides (:func:`body_parts`) are paired; joints left
    over take a bone of exactly their name. No bone serves two joints, and each
    joint's bone is below the bone of the nearest joint above it that has one,
    in the hierarchy the parts were read with (a bone that is not is dropped).
    """
    bone_parts, hierarchy, notes = _read_rig(bone_names, bone_parents)
    result: list[int | None] = [None] * len(joint_names)
    for part, joint in body_parts(joint_names, joint_parents).items():
        result[joint] = bone_parts.get(part)
    used = {bone for bone in result if bone is not None}
    bone_index = {name: index for index, name in enumerate(bone_names)}
    for joint, name in enumerate(joint_names):
        if result[joint] is None and bone_index.get(name) not in used | {None}:
            result[joint] = bone_index[name]
            used.add(result[joint])
    dropped = _drop_against_hierarchy(joint_names, joint_parents, bone_names, _Tree(hierarchy), result)
    # a bone of a joint's name left out as a limb's part already has its note
    return result, notes + [note for note in dropped if not any(note.split(" (")[0] in seen for seen in notes)]


def _drop_against_hierarchy(joint_names, joint_parents, bone_names, tree: _Tree, result) -> list[str]:
    """Leaves out (in ``result``) each joint's bone that is not below the bone of its nearest mapped
    ancestor joint; returns a note per bone left out, but for those below a joint left out before."""
    joints = _Tree(joint_parents)
    notes, dropped = [], set()
    for joint in sorted(range(len(joint_names)), key=lambda joint: joints.depth[joint]):
        if result[joint] is None:
            continue
        path = joints.path_up(joint)[1:]
        above = next((a for a in path if result[a] is not None), None)
        if above is None or tree.is_below(result[joint], result[above]):
            continue
        if not dropped.intersection(path[: path.index(above)]):
            how = _hangs_apart(tree, result[joint], result[above])
            notes.append(
                f"bone '{bone_names[result[joint]]}' ({joint_names[joint]}) {how} "
                f"'{bone_names[result[above]]}' ({joint_names[above]})"
            )
        result[joint] = None
        dropped.add(joint)
    return notes


def missing_core_joints(
    joint_names: Sequence[str], joint_parents: Sequence[int], joint_bones: Sequence[int | str | None]
) -> list[str]:
    """The joints of :data:`CORE_PARTS` that the skeleton has but ``joint_bones`` leaves without a bone."""
    parts = body_parts(joint_names, joint_parents)
    mapped = {joint for joint, bone in enumerate(joint_bones) if bone is not None and bone != ""}
    missing = []
    for part in CORE_PARTS:
        joints = [parts[name] for name in ((part, "chest") if part == "spine" else (part,)) if name in parts]
        if joints and not mapped.intersection(joints):
            missing.append(joint_names[joints[0]])
    return missing
