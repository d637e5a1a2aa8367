"""BVH motion capture files: reading them into a :class:`Motion` and writing one back.

A BVH file is a HIERARCHY of joints (OFFSET, CHANNELS, nested JOINTs and End
Sites) followed by a MOTION block with one line of channel values per frame.
Every joint may have any of the six channels in any order; its rotation
channels give the Euler order (``Zrotation Xrotation Yrotation`` is ``"ZXY"``,
R = Rz @ Rx @ Ry) and its position channels, where present, replace its
OFFSET for that frame.

A :class:`Motion` keeps only the root's trajectory: every other joint sits at
its constant OFFSET (docs/benchmark.md). A static dummy root with a single child
joint, such as Bandai-Namco's ``joint_Root``, is folded into that child so the
joint that carries the motion becomes the root.

This module is imported inside Blender, so it must not import torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rotations
from .skeleton import Motion, Skeleton

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_CHANNEL_BY_LOWER_NAME = {name.lower(): name for name in POSITION_CHANNELS + ROTATION_CHANNELS}
_EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
# frame rates a take can have (Blender's scene frame rate is a whole number from 1 up)
SLOWEST_FRAME_TIME = 1.0  # seconds: 1 frame per second
FASTEST_FRAME_TIME = 1e-4  # seconds: 10,000 frames per second


class BVHError(ValueError):
    """A file that is not a valid BVH file; the message names the file and line."""

    def __init__(self, path: str | Path, line: int, message: str):
        super().__init__(f"{path}, line {line}: {message}")
        self.path = str(path)
        self.line = line


@dataclass
class BVHJoint:
    name: str
    parent: int  # index into BVHFile.joints, -1 for the root
    offset: np.ndarray  # (3,)
    channels: tuple[str, ...]  # canonical channel names, in file order
    first_column: int  # column of channels[0] in the MOTION lines
    line: int  # line of the ROOT / JOINT keyword, for error messages
    end_site: np.ndarray | None = None

    def columns(self, names: tuple[str, ...]) -> list[tuple[int, int]]:
        """(i, column) for each ``names[i]`` that the joint has among its channels."""
        return [
            (axis, self.first_column + self.channels.index(name))
            for axis, name in enumerate(names)
            if name in self.channels
        ]

    @property
    def euler_order(self) -> str | None:
        """The order of the rotation channels, e.g. ``"ZXY"``; None without rotation channels."""
        order = "".join(channel[0] for channel in self.channels if channel in ROTATION_CHANNELS)
        return order or None


@dataclass
class BVHFile:
    """A BVH file as written: its joints in file order and the raw channel values."""

    joints: list[BVHJoint]
    frame_time: float
    channel_values: np.ndarray  # (T, C), in the units of the file (degrees for rotations)

    @property
    def num_frames(self) -> int:
        return self.channel_values.shape[0]

    def local_translations(self) -> np.ndarray:
        """(T, J, 3): per frame, each joint's position channels where it has them, else its OFFSET."""
        offsets = np.array([joint.offset for joint in self.joints])
        translations = np.repeat(offsets[None], self.num_frames, axis=0)
        for index, joint in enumerate(self.joints):
            for axis, column in joint.columns(POSITION_CHANNELS):
                translations[:, index, axis] = self.channel_values[:, column]
        return translations

    def local_quaternions(self) -> np.ndarray:
        """(T, J, 4) local rotations; identity for joints without rotation channels."""
        quaternions = np.zeros((self.num_frames, len(self.joints), 4))
        quaternions[..., 0] = 1.0
        # one conversion per Euler order rather than per joint: most files use a single order
        joints_by_order: dict[str, list[int]] = {}
        for index, joint in enumerate(self.joints):
            if joint.euler_order is not None:
                joints_by_order.setdefault(joint.euler_order, []).append(index)
        for order, indices in joints_by_order.items():
            channels_in_order = tuple(f"{axis}rotation" for axis in order)
            columns = [[column for _, column in self.joints[index].columns(channels_in_order)] for index in indices]
            angles = np.radians(self.channel_values[:, columns])  # (T, len(indices), 3) in the order's axes
            quaternions[:, indices] = rotations.euler_angles_to_quaternion(angles, order)
        return quaternions


class _HierarchyTokens:
    """The words of the HIERARCHY section, each with the number of the line it is on."""

    def __init__(self, path: str | Path, lines: list[str]):
        self.path = path
        self._words = [(word, number) for number, line in enumerate(lines, start=1) for word in line.split()]
        self._position = 0
        self._last_line = max(len(lines), 1)

    @property
    def line(self) -> int:
        """The line of the next word (or the last line once all words are taken)."""
        if self._position < len(self._words):
            return self._words[self._position][1]
        return self._last_line

    def error(self, message: str, line: int | None = None) -> BVHError:
        return BVHError(self.path, self.line if line is None else line, message)

    def peek(self) -> str | None:
        return self._words[self._position][0] if self._position < len(self._words) else None

    def take(self, what: str) -> str:
        word = self.peek()
        if word is None:
            raise self.error(f"file ends in the HIERARCHY section where {what} was expected")
        self._position += 1
        return word

    def take_rest_of_line(self, line: int) -> list[str]:
        words = []
        while self._position < len(self._words) and self._words[self._position][1] == line:
            words.append(self._words[self._position][0])
            self._position += 1
        return words

    def expect(self, keyword: str) -> None:
        line = self.line
        word = self.take(repr(keyword))
        if word.upper() != keyword.upper():
            raise self.error(f"expected {keyword!r}, found {word!r}", line)

    def take_float(self, what: str) -> float:
        line = self.line
        word = self.take(what)
        try:
            value = float(word)
        except ValueError:
            raise self.error(f"{what} must be a number, found {word!r}", line) from None
        if not np.isfinite(value):
            raise self.error(f"{what} must be a finite number, found {word!r}", line)
        return value

    def take_offset(self) -> np.ndarray:
        self.expect("OFFSET")
        return np.array([self.take_float(f"OFFSET {axis}") for axis in "XYZ"])


def _parse_channels(tokens: _HierarchyTokens, joint_name: str) -> tuple[str, ...]:
    tokens.expect("CHANNELS")
    line = tokens.line
    count = tokens.take("the channel count")
    if not count.isdigit():
        raise tokens.error(f"channel count of joint {joint_name!r} must be a whole number, found {count!r}", line)
    channels = []
    for _ in range(int(count)):
        line = tokens.line
        word = tokens.take("a channel name")
        channel = _CHANNEL_BY_LOWER_NAME.get(word.lower())
        if channel is None:
            raise tokens.error(f"unknown channel name {word!r} in joint {joint_name!r}", line)
        if channel in channels:
            raise tokens.error(f"channel {channel} appears twice in joint {joint_name!r}", line)
        channels.append(channel)
    num_rotations = sum(channel in ROTATION_CHANNELS for channel in channels)
    if num_rotations not in (0, 3):
        raise tokens.error(f"joint {joint_name!r} has {num_rotations} rotation channels; BVH needs 0 or 3", line)
    return tuple(channels)


def _open_joint(tokens: _HierarchyTokens, joints: list[BVHJoint], parent: int, first_column: int, line: int) -> int:
    """Reads a ROOT / JOINT block's head (keyword on ``line``) up to its CHANNELS; returns the joint's index."""
    # the name is the rest of the keyword's line; names with spaces are joined the way Blender's importer does
    name = "_".join(tokens.take_rest_of_line(line))
    if not name:
        raise tokens.error("joint without a name", line)
    tokens.expect("{")
    offset = tokens.take_offset()
    channels = _parse_channels(tokens, name)
    joints.append(BVHJoint(name, parent, offset, channels, first_column, line))
    return len(joints) - 1


def _parse_joint_tree(tokens: _HierarchyTokens, joints: list[BVHJoint], line: int) -> None:
    """Parses the ROOT block whose keyword is on ``line``, every joint inside it included, in file order.

    The open blocks are kept on a list rather than the Python stack: a chain of a thousand joints
    (a rope, a tail) would otherwise end in a RecursionError instead of a skeleton.
    """
    open_joints = [_open_joint(tokens, joints, parent=-1, first_column=0, line=line)]
    next_column = len(joints[0].channels)
    while open_joints:
        joint = joints[open_joints[-1]]
        line = tokens.line
        word = tokens.take("'}'")
        if word.upper() == "JOINT":
            child = _open_joint(tokens, joints, open_joints[-1], next_column, line)
            next_column += len(joints[child].channels)
            open_joints.append(child)
        elif word.upper() == "END":
            tokens.expect("Site")
            tokens.expect("{")
            if joint.end_site is not None:
                raise tokens.error(f"joint {joint.name!r} has a second End Site", line)
            joint.end_site = tokens.take_offset()
            tokens.expect("}")
        elif word == "}":
            open_joints.pop()
        else:
            raise tokens.error(f"expected JOINT, End Site or '}}' in joint {joint.name!r}, found {word!r}", line)


def _parse_hierarchy(path: str | Path, lines: list[str]) -> list[BVHJoint]:
    tokens = _HierarchyTokens(path, lines)
    if tokens.peek() is None or tokens.peek().upper() != "HIERARCHY":
        raise tokens.error("not a BVH file: it does not start with HIERARCHY")
    tokens.take("HIERARCHY")
    line = tokens.line
    tokens.expect("ROOT")
    joints: list[BVHJoint] = []
    _parse_joint_tree(tokens, joints, line)
    if tokens.peek() is not None:
        raise tokens.error(f"expected MOTION after the root joint, found {tokens.peek()!r} (one ROOT per file)")
    return joints


def _motion_header_value(path: str | Path, lines: list[str], index: int, label: str) -> str:
    """The value of a 'Frames:' or 'Frame Time:' line (lines[index]) of the MOTION block."""
    if index >= len(lines):
        raise BVHError(path, len(lines), f"file ends before the {label!r} line of the MOTION block")
    words = lines[index].split()
    label_words = label.split()
    if len(words) != len(label_words) + 1 or [w.lower() for w in words[:-1]] != [w.lower() for w in label_words]:
        raise BVHError(path, index + 1, f"expected {label!r} followed by one value, found {lines[index].strip()!r}")
    return words[-1]


def _frame_lines_error(path: str | Path, rows: list[str], first_line: int, num_frames: int, num_channels: int):
    """Finds the first faulty line of the MOTION block (the slow path, only once something is wrong)."""
    frames_seen = 0
    for number, row in enumerate(rows, start=first_line):
        values = row.split()
        if not values:
            continue
        if frames_seen == num_frames:
            return BVHError(path, number, f"more frame lines than the {num_frames} that 'Frames:' states")
        if len(values) != num_channels:
            return BVHError(path, number, f"expected {num_channels} values (one per channel), found {len(values)}")
        for value in values:
            try:
                float(value)
            except ValueError:
                return BVHError(path, number, f"value {value!r} is not a number")
        frames_seen += 1
    return BVHError(
        path,
        first_line + len(rows) - 1,
        f"MOTION block ends after {frames_seen} of the {num_frames} frames that 'Frames:' states",
    )


def _non_finite_error(path: str | Path, rows: list[str], first_line: int, values: np.ndarray, joints) -> BVHError:
    """Names the first value that is nan or inf (numpy reads both, and 1e999 as inf): line, frame, channel."""
    frame, column = np.argwhere(~np.isfinite(values))[0]
    frame_lines = [number for number, row in enumerate(rows, start=first_line) if row.split()]
    joint = next(joint for joint in joints if joint.first_column + len(joint.channels) > column)
    channel = joint.channels[column - joint.first_column]
    word = rows[frame_lines[frame] - first_line].split()[column]
    return BVHError(
        path,
        frame_lines[frame],
        f"frame {frame}, channel {channel} of joint {joint.name!r}: {word!r} is not a finite number",
    )


def _parse_frames(path: str | Path, rows: list[str], first_line: int, num_frames: int, joints: list[BVHJoint]):
    """The MOTION lines -> (num_frames, num_channels) values, parsed by numpy in one go."""
    num_channels = sum(len(joint.channels) for joint in joints)
    values = None
    try:
        if any(row.strip() for row in rows):
            values = np.loadtxt(rows, dtype=np.float64, comments=None, ndmin=2)
        else:
            values = np.zeros((0, num_channels))
    except ValueError:
        pass
    if values is None or values.shape != (num_frames, num_channels):
        raise _frame_lines_error(path, rows, first_line, num_frames, num_channels)
    if not np.isfinite(values).all():
        raise _non_finite_error(path, rows, first_line, values, joints)
    return values


def parse_bvh(path: str | Path) -> BVHFile:
    """Reads a BVH file as written: joints, frame time and raw channel values."""
    with open(path, encoding="utf-8", errors="replace") as file:
        lines = file.read().splitlines()
    motion_index = next((i for i, line in enumerate(lines) if line.strip().upper() == "MOTION"), len(lines))
    joints = _parse_hierarchy(path, lines[:motion_index])
    if motion_index == len(lines):
        raise BVHError(path, len(lines), "file ends without a MOTION block")

    frames_word = _motion_header_value(path, lines, motion_index + 1, "Frames:")
    if not frames_word.isdigit():
        raise BVHError(path, motion_index + 2, f"frame count must be a whole number, found {frames_word!r}")
    if int(frames_word) == 0:
        raise BVHError(path, motion_index + 2, "'Frames: 0': the file holds no motion")
    frame_time = _frame_time(path, lines, motion_index + 2)
    first_row = motion_index + 3
    values = _parse_frames(path, lines[first_row:], first_row + 1, int(frames_word), joints)
    return BVHFile(joints, frame_time, values)


def _frame_time(path: str | Path, lines: list[str], index: int) -> float:
    """Seconds per frame from the 'Frame Time:' line (lines[index]); refused outside the rates a take can have."""
    word = _motion_header_value(path, lines, index, "Frame Time:")
    try:
        frame_time = float(word)
    except ValueError:
        raise BVHError(path, index + 1, f"frame time must be a number, found {word!r}") from None
    # written as a negated range test so that nan fails it too
    if not FASTEST_FRAME_TIME <= frame_time <= SLOWEST_FRAME_TIME:
        raise BVHError(
            path,
            index + 1,
            f"frame time {word} s is not a frame rate a take can have: it must lie between "
            f"{FASTEST_FRAME_TIME:g} s and {SLOWEST_FRAME_TIME:g} s (10,000 to 1 frames per second)",
        )
    return frame_time


def read_bvh(path: str | Path, fold_root: bool | None = None) -> Motion:
    """Reads a BVH file into a :class:`Motion`.

    ``fold_root``: fold the root into its only child joint (the child's global
    transform becomes the root's, per frame, and the old root is dropped).
    None folds exactly when the root has one child joint, the mark of a dummy
    root such as Bandai-Namco's ``joint_Root``; LAFAN1's ``Hips`` (three
    children) stays.
    """
    bvh = parse_bvh(path)
    joints = bvh.joints
    translations = bvh.local_translations()
    quaternions = bvh.local_quaternions()
    root_children = [index for index, joint in enumerate(joints) if joint.parent == 0]
    if fold_root is None:
        fold_root = len(root_children) == 1
    if fold_root:
        if len(root_children) != 1:
            raise BVHError(
                path, joints[0].line, f"cannot fold root {joints[0].name!r}: it has {len(root_children)} child joints"
            )
        # the child is the next joint in file order, so dropping joint 0 keeps parents before children
        root_rotation = quaternions[:, 0]
        root_positions = translations[:, 0] + rotations.quaternion_apply(root_rotation, translations[:, 1])
        quaternions[:, 1] = rotations.quaternion_multiply(root_rotation, quaternions[:, 1])
        joints, quaternions = joints[1:], quaternions[:, 1:]
        parents = [joint.parent - 1 for joint in joints]
    else:
        root_positions = translations[:, 0]
        parents = [joint.parent for joint in joints]

    skeleton = Skeleton(
        names=[joint.name for joint in joints],
        parents=np.array(parents),
        offsets=np.array([joint.offset for joint in joints]),
        end_sites={index: joint.end_site for index, joint in enumerate(joints) if joint.end_site is not None},
    )
    local_quaternions = rotations.remove_quaternion_sign_flips(rotations.standardize_quaternion(quaternions))
    return Motion(skeleton, root_positions, local_quaternions, bvh.frame_time, name=Path(path).stem)


def _format_vector(values: np.ndarray) -> str:
    return " ".join(f"{value:.10g}" for value in values)


def _check_finite(motion: Motion, values: np.ndarray) -> None:
    """Refuses to write nan or inf: a reader would refuse the file, and Blender would import garbage."""
    offsets = np.concatenate([motion.skeleton.offsets.ravel(), *map(np.ravel, motion.skeleton.end_sites.values())])
    if not np.isfinite(offsets).all():
        raise ValueError(f"{motion.name or 'motion'}: a joint offset is not a finite number; nothing written")
    if not np.isfinite(values).all():
        frame = int(np.argwhere(~np.isfinite(values))[0][0])
        raise ValueError(f"{motion.name or 'motion'}: frame {frame} is not finite (nan or inf); nothing written")
    if not FASTEST_FRAME_TIME <= motion.frame_time <= SLOWEST_FRAME_TIME:  # what read_bvh takes back
        raise ValueError(f"{motion.name or 'motion'}: frame time {motion.frame_time} s cannot be written to BVH")


def write_bvh(path: str | Path, motion: Motion, euler_order: str = "ZXY") -> None:
    """Writes ``motion`` as BVH: the root with position and rotation channels, every other joint rotations only.

    Joints are written depth first (children in index order), the order a
    reader gets them back in. Values carry six decimals.
    """
    euler_order = euler_order.upper()
    if euler_order not in _EULER_ORDERS:
        raise ValueError(f"BVH Euler order must be a permutation of XYZ, not {euler_order!r}")
    skeleton = motion.skeleton
    for name in skeleton.names:
        if not name or any(character.isspace() for character in name):
            raise ValueError(f"{motion.name or 'motion'}: joint name {name!r} cannot be written to BVH (whitespace)")
    rotation_channels = " ".join(f"{axis}rotation" for axis in euler_order)

    lines = ["HIERARCHY"]
    order: list[int] = []  # joints as the file lists them, the column order of the MOTION lines
    # depth first through a list of pending steps rather than recursion, so that a chain of a
    # thousand joints is written as readily as it is read; a step opens a joint or closes it
    pending = [(0, 0, "open")]
    while pending:
        joint, depth, step = pending.pop()
        indent = "\t" * depth
        if step == "close":
            if joint in skeleton.end_sites:
                end_site = _format_vector(skeleton.end_sites[joint])
                lines += [f"{indent}\tEnd Site", f"{indent}\t{{", f"{indent}\t\tOFFSET {end_site}", f"{indent}\t}}"]
            lines.append(f"{indent}}}")
            continue
        order.append(joint)
        if joint == 0:
            lines.append(f"ROOT {skeleton.names[joint]}")
            channels = f"CHANNELS 6 {' '.join(POSITION_CHANNELS)} {rotation_channels}"
        else:
            lines.append(f"{indent}JOINT {skeleton.names[joint]}")
            channels = f"CHANNELS 3 {rotation_channels}"
        offset = _format_vector(skeleton.offsets[joint])
        lines.extend([f"{indent}{{", f"{indent}\tOFFSET {offset}", f"{indent}\t{channels}"])
        pending.append((joint, depth, "close"))
        pending.extend((child, depth + 1, "open") for child in reversed(skeleton.children(joint)))

    lines += ["MOTION", f"Frames: {motion.num_frames}", f"Frame Time: {motion.frame_time:.10g}"]

    euler = rotations.quaternion_to_euler_angles(motion.local_quaternions[:, order], euler_order)
    # adding whole turns keeps each rotation; without it, angles wrapping at +-180 degrees would make
    # Euler curves (e.g. Blender's NATIVE import) spin through a full turn between two frames
    euler = np.degrees(np.unwrap(euler, axis=0))
    values = np.concatenate([motion.root_positions, euler.reshape(motion.num_frames, 3 * len(order))], axis=1)
    _check_finite(motion, values)
    with open(path, "w", encoding="utf-8", newline="\n") as file:
        file.write("\n".join(lines) + "\n")
        np.savetxt(file, values, fmt="%.6f", delimiter=" ")
