"""BVH (Biovision Hierarchy) reader and writer.

Conventions handled here, at the edge:

- Rotation channels are applied in the order listed (``Zrotation Yrotation
  Xrotation`` means ``R = Rz @ Ry @ Rx``), any order, in degrees in the file
  and radians inside.
- Position channels (on any joint) follow one of two conventions,
  ``absolute`` (the channel is the translation: Blender's exporter and
  importer, the Holden-style readers) or ``relative`` (the channel is added
  to the OFFSET: iClone). ``positions="auto"`` picks one per file by the
  rule in ``refm_opt.io.bvh_positions``; the clip records the choice and
  why. New files are written ``absolute`` (OFFSET = rest translation,
  channels = the translation, as Blender writes and reads); a writer given
  a file's own convention (a BVH target) keeps it.
- The frame count in the header must match the frames present (a file
  holding more or fewer frames is refused); the frame rate must lie in
  (0, 1000] fps, and frame times are written with ten significant digits.
- The hierarchy is parsed and written without recursion, so skeletons of
  any depth are read.
- ``End Site`` blocks become joints with ``is_end=True`` named
  ``<parent>_End`` (or with a numeric suffix where that name is taken).
- Lengths are converted to metres by ``units`` (a name, a factor or
  ``"auto"``: see ``refm_opt.units``).
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refm_opt import quaternion as quat
from refm_opt.chunks import frame_chunks
from refm_opt.errors import InputError
from refm_opt.io.atomic import atomic_write_bytes
from refm_opt.io.bvh_positions import (
    POSITION_CONVENTIONS,
    PositionChoice,
    all_translations,
    channel_values,
    choose_convention,
    local_translations,
)
from refm_opt.io.input_file import read_input_lines
from refm_opt.skeleton import Motion, Skeleton, check_fps
from refm_opt.units import guess_unit, skeleton_span, unit_factor

_CHANNEL = re.compile(r"^([xyz])(position|rotation)$", re.IGNORECASE)
DEFAULT_ROT_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
DEFAULT_POS_CHANNELS = ("Xposition", "Yposition", "Zposition")
MAX_CHANNELS = 6  # three position and three rotation channels


@dataclass(frozen=True)
class BvhClip:
    """What a BVH file holds.

    Attributes
    ----------
    skeleton : Skeleton (metres).
    motion : Motion (metres, radians inside quaternions).
    channels : tuple of tuple of str, length J
        Channel names per joint as in the file (empty for End Sites), so a
        writer can reproduce the layout.
    unit : str
        The unit the file was read in (name or factor as text).
    positions : PositionChoice
        How the position channels were read (``absolute`` or ``relative``) and why.
    """

    skeleton: Skeleton
    motion: Motion
    channels: tuple[tuple[str, ...], ...]
    unit: str
    positions: PositionChoice = PositionChoice("absolute", "default")


MAX_OFFSET = 1e9  # file units: no bone is longer (1,000 km in millimetres); larger numbers are corrupt


class _Tokens:
    """Whitespace tokens of the HIERARCHY part with their line numbers."""

    def __init__(self, lines: list[str], path: str):
        self.items: list[tuple[str, int]] = []
        self.path = path
        self.motion_line = None
        for n, line in enumerate(lines, start=1):
            toks = line.replace("{", " { ").replace("}", " } ").split()
            if toks and toks[0].upper() == "MOTION":
                self.motion_line = n
                break
            self.items.extend((t, n) for t in toks)
        self.pos = 0

    def peek(self) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise InputError("unexpected end of HIERARCHY (file truncated?)", self.path, f"line {last}")
        return self.items[self.pos]

    def next(self) -> tuple[str, int]:
        tok = self.peek()
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next()
        if tok.upper() != word.upper():
            raise InputError(f"expected {word!r}, found {tok!r}", self.path, f"line {line}")
        return line

    def floats(self, n: int) -> np.ndarray:
        vals = []
        for _ in range(n):
            tok, line = self.next()
            try:
                vals.append(float(tok))
            except ValueError:
                raise InputError(f"expected a number, found {tok!r}", self.path, f"line {line}") from None
            if not np.isfinite(vals[-1]):
                raise InputError(f"value {tok!r} is not finite", self.path, f"line {line}")
            if abs(vals[-1]) > MAX_OFFSET:
                raise InputError(f"offset {tok!r} is beyond {MAX_OFFSET:g} file units (a corrupt number?)", self.path,
                                 f"line {line}")
        return np.array(vals)


@dataclass
class _OpenJoint:
    """A joint block the hierarchy parser is inside: its joint's index, the lines seen so far, whether it has a child."""

    index: int
    name_line: int
    offset_line: int | None = None
    channels_line: int | None = None
    has_child: bool = False


def _parse_hierarchy(tokens: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []
    path = tokens.path

    tokens.expect("HIERARCHY")
    tok, line = tokens.next()
    if tok.upper() != "ROOT":
        raise InputError(f"expected 'ROOT', found {tok!r}", path, f"line {line}")

    used: set[str] = set()
    open_joints: list[_OpenJoint] = []  # every joint whose block is open, innermost last

    def open_joint(parent: int, name_line: int, end: bool, name: str) -> None:
        if name in used:
            raise InputError(f"joint name {name!r} is used twice", path, f"line {name_line}")
        used.add(name)
        names.append(name)
        parents.append(parent)
        is_end.append(end)
        channels.append(())
        offsets.append(np.zeros(3))
        tokens.expect("{")
        open_joints.append(_OpenJoint(len(names) - 1, name_line))

    root_name, root_line = tokens.next()
    open_joint(-1, root_line, False, root_name)
    while open_joints:
        block = open_joints[-1]
        idx = block.index
        name, end = names[idx], is_end[idx]
        tok, line = tokens.next()
        key = tok.upper()
        first = {"OFFSET": block.offset_line, "CHANNELS": block.channels_line}.get(key)
        if key == "}":
            if block.offset_line is None:
                raise InputError(f"joint {name!r} has no OFFSET", path, f"line {block.name_line}")
            open_joints.pop()
        elif first is not None:
            # Which of the two counts would be a guess (Blender's importer reads the lines after the name by position).
            raise InputError(f"joint {name!r} has a second {key} (the first on line {first})", path, f"line {line}")
        elif key == "OFFSET":
            offsets[idx] = tokens.floats(3)
            block.offset_line = line
        elif key == "CHANNELS" and not end and block.has_child:
            # The motion's columns follow the CHANNELS lines in file order, which this reader takes to be the joints'.
            raise InputError(f"joint {name!r} lists its CHANNELS after a child joint (they come before its children)",
                             path, f"line {line}")
        elif key == "CHANNELS" and not end:
            block.channels_line = line
            cnt_tok, cnt_line = tokens.next()
            if not cnt_tok.isdigit() or int(cnt_tok) > MAX_CHANNELS:
                raise InputError(f"expected a channel count of 0 to {MAX_CHANNELS}, found {cnt_tok!r}", path,
                                 f"line {cnt_line}")
            chans = []
            for _ in range(int(cnt_tok)):
                c, cl = tokens.next()
                m = _CHANNEL.match(c)
                if not m:
                    raise InputError(f"unknown channel {c!r} on joint {name!r}", path, f"line {cl}")
                chans.append(m.group(1).upper() + m.group(2).lower())
            if len(set(chans)) != len(chans):
                raise InputError(f"joint {name!r} lists a channel twice: {chans}", path, f"line {cnt_line}")
            channels[idx] = tuple(chans)
        elif key == "JOINT" and not end:
            block.has_child = True
            child, cline = tokens.next()
            open_joint(idx, cline, False, child)
        elif key == "END" and not end:
            block.has_child = True
            tokens.expect("Site")
            base = f"{name}_End"
            end_name, k = base, 1
            while end_name in used:
                k += 1
                end_name = f"{base}{k}"
            open_joint(idx, line, True, end_name)
        else:
            raise InputError(f"unexpected {tok!r} in joint {name!r}", path, f"line {line}")
    if tokens.pos < len(tokens.items):
        tok, line = tokens.peek()
        raise InputError(
            f"unexpected {tok!r} after the root joint (a second ROOT is not supported)", path, f"line {line}"
        )
    if tokens.motion_line is None:
        raise InputError("no MOTION section (file truncated?)", path)
    return names, parents, np.array(offsets), channels, is_end


def _parse_motion(lines: list[str], start: int, num_channels: int, path: str) -> tuple[np.ndarray, float, int]:
    """Frame values (T, C) and the frame time from the MOTION section starting at ``start`` (0-based)."""
    def header(i: int, key: str) -> str:
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise InputError(f"missing '{key}' line (file truncated?)", path, f"line {i}")
        text = lines[i].strip()
        if not text.lower().replace(" ", "").startswith(key.lower().replace(" ", "")):
            raise InputError(f"expected '{key}', found {text[:40]!r}", path, f"line {i + 1}")
        return text.split(":", 1)[1].strip() if ":" in text else "", i + 1

    value, i = header(start + 1, "Frames:")
    try:
        frames = int(value)
    except ValueError:
        raise InputError(f"frame count {value!r} is not an integer", path, f"line {i}") from None
    value, i = header(i, "Frame Time:")
    try:
        frame_time = float(value)
    except ValueError:
        raise InputError(f"frame time {value!r} is not a number", path, f"line {i}") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(f"frame time must be positive, got {value!r}", path, f"line {i}")
    check_fps(_snap_fps(frame_time), path, f"line {i} (frame time {value})")  # the rate the clip will have
    if frames <= 0:
        raise InputError(f"the clip has {frames} frames (empty clip)", path, f"line {i - 1}")
    body = lines[i:]
    rows = [ln for ln in body if ln.strip()]
    data = _frame_values(rows[:frames], num_channels) if len(rows) >= frames else None
    if data is None:
        # Find the first bad line for the message.
        k = 0
        for n, ln in enumerate(body, start=i + 1):
            if not ln.strip():
                continue
            toks = ln.split()
            try:
                [float(t) for t in toks]
            except ValueError:
                bad = next(t for t in toks if not _is_float(t))
                raise InputError(f"frame {k}: {bad!r} is not a number", path, f"line {n}") from None
            if len(toks) != num_channels:
                raise InputError(
                    f"frame {k} has {len(toks)} values, the hierarchy declares {num_channels} channels", path, f"line {n}"
                )
            k += 1
            if k == frames:
                break
        raise InputError(f"the header says {frames} frames but only {k} are present (file truncated?)", path,
                         f"line {len(lines)}")
    if len(rows) > frames:
        extra_line = i + 1 + [n for n, ln in enumerate(body) if ln.strip()][frames]
        raise InputError(f"the header says {frames} frames but the file holds {len(rows)}; fix the 'Frames:' line",
                         path, f"line {extra_line}")
    if not np.isfinite(data).all():
        t, c = np.argwhere(~np.isfinite(data))[0]
        line_no = i + 1 + [n for n, ln in enumerate(body) if ln.strip()][t]
        raise InputError(f"frame {t}, channel {c}: value {data[t, c]} is not finite", path, f"line {line_no}")
    return data, frame_time, frames


def _frame_values(rows: list[str], num_channels: int) -> np.ndarray | None:
    """(T, C) floats of the frame lines, parsed in chunks; None when a line is not ``C`` numbers (the caller
    then finds it for the message)."""
    data = np.empty((len(rows), num_channels))
    for a, b in frame_chunks(len(rows)):  # memory stays bounded by one chunk's text, not the clip's
        chunk = rows[a:b]
        try:
            values = np.array(" ".join(chunk).split(), dtype=float)
        except ValueError:
            return None
        if values.size != len(chunk) * num_channels:
            return None
        data[a:a + len(chunk)] = values.reshape(len(chunk), num_channels)
    return data


def _is_float(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


_AXES = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}


def _rotation_from_channels(axes: str, degrees: np.ndarray) -> np.ndarray:
    """Product of elementary rotations (..., 4) for channel ``axes`` (e.g. ``"ZYX"``) in listed order.

    ``degrees`` is (..., len(axes)); any sequence of 1 to 3 axes is accepted.
    """
    rad = np.deg2rad(degrees)
    if len(axes) == 3 and len(set(axes)) == 3:
        return quat.from_euler(rad, axes)
    q = quat.identity(rad.shape[:-1])
    for k, ax in enumerate(axes):
        q = quat.multiply(q, quat.from_axis_angle(_AXES[ax], rad[..., k]))
    return q


def _snap_fps(frame_time: float) -> float:
    """Frames per second from a frame time, snapped to the integer when within 0.01 fps.

    Frame times are stored with few digits (``0.016667`` for 60 fps); the snap
    keeps such clips at their intended rate.
    """
    fps = 1.0 / frame_time
    return float(round(fps)) if abs(fps - round(fps)) < 0.01 else fps


def read_bvh(path: str | Path, units: str | float = "auto", positions: str = "auto") -> BvhClip:
    """Read a BVH file.

    Parameters
    ----------
    path : file to read.
    units : ``"auto"`` (guess from the skeleton's span, see ``refm_opt.units``),
        a unit name (``m, dm, cm, mm, in``) or metres per file unit.
    positions : ``"auto"``, ``"absolute"`` or ``"relative"``: how position
        channels relate to OFFSETs (see ``refm_opt.io.bvh_positions``).

    Returns
    -------
    BvhClip with skeleton, motion (T frames), channel layout, unit and the position convention read.

    Raises
    ------
    InputError naming the file and line for malformed, truncated or
    non-finite input, zero frames, duplicate joints, unknown channels, a
    joint's second OFFSET or CHANNELS, or CHANNELS after the joint's children.
    """
    path = Path(path)
    if positions not in POSITION_CONVENTIONS:
        raise InputError(f"BVH positions must be one of {', '.join(POSITION_CONVENTIONS)}, got {positions!r}", path)
    lines = read_input_lines(path)
    spath = str(path)
    tokens = _Tokens(lines, spath)
    names, parents, offsets, channels, is_end = _parse_hierarchy(tokens)
    J = len(names)
    num_channels = sum(len(c) for c in channels)
    data, frame_time, frames = _parse_motion(lines, tokens.motion_line - 1, num_channels, spath)
    del lines, tokens  # the file's text (as large as the arrays below) is not needed any more

    if units == "auto":
        unit_name = guess_unit(skeleton_span(np.array(parents), offsets))
        scale = unit_factor(unit_name)
    else:
        try:
            scale = unit_factor(units)
        except ValueError as exc:
            raise InputError(str(exc), path) from None
        unit_name = str(units)

    rotations = quat.identity((frames, J))
    positioned = [j for j, chans in enumerate(channels) if any(c.endswith("position") for c in chans)]
    slot = {j: k for k, j in enumerate(positioned)}
    values = np.zeros((frames, len(positioned), 3))  # position channels of the joints that have them
    has_channel = np.zeros((J, 3), bool)
    # Group joints by rotation-channel sequence so each group converts at once.
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(channels):
        for k, c in enumerate(chans):
            if c.endswith("position"):
                values[:, slot[j], "XYZ".index(c[0])] = data[:, col + k]
                has_channel[j, "XYZ".index(c[0])] = True
        axes = "".join(c[0] for c in chans if c.endswith("rotation"))
        if axes:
            joints, cols = groups.setdefault(axes, ([], []))
            joints.append(j)
            cols.append([col + k for k, c in enumerate(chans) if c.endswith("rotation")])
        col += len(chans)
    for axes, (joints, cols) in groups.items():
        for a, b in frame_chunks(frames):  # the Euler conversion's temporaries stay small
            rotations[a:b, joints] = _rotation_from_channels(axes, data[a:b, np.array(cols)])

    file_skeleton = Skeleton(tuple(names), np.array(parents), offsets, quat.identity((J,)), np.array(is_end))
    fps = _snap_fps(frame_time)
    joints = np.array(positioned, dtype=np.int64)
    choice = choose_convention(file_skeleton, rotations, values, joints, has_channel, positions)
    moved = local_translations(offsets, values, joints, has_channel, choice.convention)
    root = moved[:, 0] if positioned[:1] == [0] else np.broadcast_to(offsets[0], (frames, 3))
    joint_tr = all_translations(offsets, moved, joints) * scale if has_channel[1:].any() else None
    motion = Motion(rotations, root * scale, fps, joint_tr)
    return BvhClip(file_skeleton.scaled(scale), motion, tuple(channels), unit_name, choice)


def default_channels(skeleton: Skeleton, motion: Motion | None = None) -> tuple[tuple[str, ...], ...]:
    """A standard layout: root ``X/Y/Z position + Z/Y/X rotation``, other joints ``Z/Y/X rotation``.

    Joints whose translations are animated in ``motion`` get position channels too.
    """
    animated = np.zeros(skeleton.num_joints, bool)
    if motion is not None and motion.joint_translations is not None:
        animated = np.any(np.abs(motion.joint_translations - skeleton.offsets[None]) > 1e-9, axis=(0, 2))
    out = []
    for j in range(skeleton.num_joints):
        if skeleton.is_end[j]:
            out.append(())
        elif j == 0 or animated[j]:
            out.append(DEFAULT_POS_CHANNELS + DEFAULT_ROT_CHANNELS)
        else:
            out.append(DEFAULT_ROT_CHANNELS)
    return tuple(out)


def _writable_channels(chans: tuple[str, ...], is_root: bool, needs_position: bool) -> tuple[str, ...]:
    rot = [c for c in chans if c.endswith("rotation")]
    pos = [c for c in chans if c.endswith("position")]
    if len(rot) != 3 or len(set(c[0] for c in rot)) != 3:
        rot = list(DEFAULT_ROT_CHANNELS)
    if (is_root or needs_position) and len(pos) != 3:
        pos = list(DEFAULT_POS_CHANNELS)
    keep_order = [c for c in chans if c in rot or c in pos]
    if set(keep_order) == set(rot) | set(pos) and len(keep_order) == len(rot) + len(pos):
        return tuple(keep_order)
    return tuple(pos) + tuple(rot)


def bvh_bytes(
    skeleton: Skeleton,
    motion: Motion,
    channels: tuple[tuple[str, ...], ...] | None = None,
    units: str | float = "m",
    positions: str = "absolute",
) -> bytes:
    """BVH file content (UTF-8) for ``motion`` on ``skeleton``.

    Parameters
    ----------
    skeleton, motion : the animation (metres inside).
    channels : per-joint channel layout (e.g. ``BvhClip.channels``); default
        ``default_channels``. Layouts a BVH cannot express exactly (fewer than
        three rotation channels) are widened to three.
    units : unit of the written lengths (``"m"``, ``"cm"``, ... or metres per unit).
    positions : ``"absolute"`` (default: OFFSET = rest translation, channels =
        the translation, as Blender writes and reads) or ``"relative"``
        (channels = translation - OFFSET), e.g. a BVH target's own convention.

    Notes
    -----
    BVH has no rest orientations: the written zero pose is the skeleton's
    offsets with identity rotations, and every channel holds the absolute
    local rotation, so world joint positions are preserved exactly.
    Numbers are written with nine significant digits (rotations in degrees,
    unwrapped over time), the frame time with ten. The frame lines are
    formatted by chunks of frames (``refm_opt.chunks``), so a long clip holds
    its values table and the text, not a copy of the text per stage.
    """
    motion.check_skeleton(skeleton)
    if channels is None:
        channels = default_channels(skeleton, motion)
    if len(channels) != skeleton.num_joints:
        raise ValueError(f"channel layout has {len(channels)} joints, skeleton has {skeleton.num_joints}")
    scale = 1.0 / unit_factor(units)
    header, table = _hierarchy_and_values(skeleton, motion, channels, scale, positions)
    parts = [header.encode("utf-8")]
    for a, b in frame_chunks(table.shape[0]):
        lines = io.BytesIO()
        np.savetxt(lines, table[a:b], fmt="%.9g", delimiter=" ")
        parts.append(lines.getvalue())
    return b"".join(parts)


def bvh_text(
    skeleton: Skeleton,
    motion: Motion,
    channels: tuple[tuple[str, ...], ...] | None = None,
    units: str | float = "m",
    positions: str = "absolute",
) -> str:
    """``bvh_bytes`` as text."""
    return bvh_bytes(skeleton, motion, channels, units, positions).decode("utf-8")


def _hierarchy_and_values(skeleton: Skeleton, motion: Motion, channels: tuple[tuple[str, ...], ...], scale: float,
                          positions: str) -> tuple[str, np.ndarray]:
    """The HIERARCHY and MOTION header text and the frame values (T, C) in file units and degrees."""
    J, T = skeleton.num_joints, motion.num_frames
    local_tr = (
        motion.joint_translations.copy() if motion.joint_translations is not None
        else np.broadcast_to(skeleton.offsets, (T, J, 3)).copy()
    )
    local_tr[:, 0] = motion.root_translation
    needs_pos = np.any(np.abs(local_tr - skeleton.offsets[None]) > 1e-9, axis=(0, 2))
    written = channel_values(local_tr, skeleton.offsets, positions) * scale
    out = io.StringIO()
    columns: list[np.ndarray] = []
    out.write("HIERARCHY\n")
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing)
    while stack:
        j, depth, closing = stack.pop()
        ind = "\t" * depth
        if closing:
            out.write(f"{ind}}}\n")
            continue
        if skeleton.is_end[j]:
            out.write(f"{ind}End Site\n{ind}{{\n")
            out.write(f"{ind}\tOFFSET {_fmt_vec(skeleton.offsets[j] * scale)}\n{ind}}}\n")
            continue
        kw = "ROOT" if j == 0 else "JOINT"
        out.write(f"{ind}{kw} {skeleton.names[j]}\n{ind}{{\n")
        out.write(f"{ind}\tOFFSET {_fmt_vec(skeleton.offsets[j] * scale)}\n")
        chans = _writable_channels(channels[j], j == 0, bool(needs_pos[j]))
        out.write(f"{ind}\tCHANNELS {len(chans)} {' '.join(chans)}\n")
        rot_order = "".join(c[0] for c in chans if c.endswith("rotation"))
        eul = np.rad2deg(quat.unwrap_euler(quat.to_euler(motion.rotations[:, j], rot_order)))
        for c in chans:
            columns.append(written[:, j, "XYZ".index(c[0])] if c.endswith("position") else eul[:, rot_order.index(c[0])])
        stack.append((j, depth, True))
        stack.extend((child, depth + 1, False) for child in reversed(skeleton.children[j]))
    out.write(f"MOTION\nFrames: {T}\nFrame Time: {1.0 / motion.fps:.10g}\n")
    table = np.stack(columns, axis=1) if columns else np.zeros((T, 0))
    return out.getvalue(), table


def _fmt_vec(v: np.ndarray) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def write_bvh(
    path: str | Path,
    skeleton: Skeleton,
    motion: Motion,
    channels: tuple[tuple[str, ...], ...] | None = None,
    units: str | float = "m",
    positions: str = "absolute",
) -> None:
    """Write ``motion`` on ``skeleton`` to a BVH file atomically (see ``bvh_bytes``)."""
    atomic_write_bytes(path, bvh_bytes(skeleton, motion, channels, units, positions))
