"""BVH (Biovision hierarchy) files: read and write any hierarchy, in the file's units and axes.

``parse_bvh`` / ``read_bvh`` give a ``BvhFile``: the skeleton (End Sites included as joints named
``<parent>_end``), each joint's channel names and the raw MOTION numbers. ``motion_from_bvh`` turns
it into a ``Motion``; ``bvh_from_motion`` and ``write_bvh`` go the other way. Unit and axis
conversion (Y up, centimetres, ...) is not done here but in ``core/ingest/mocap.py``.
"""

import re
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain
from pathlib import Path

import numpy as np

from .. import checks
from ..body import quaternion as quat
from ..body.skeleton import Motion, Skeleton
from ..errors import InputError

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_AXIS = {"X": 0, "Y": 1, "Z": 2}
_CHANNEL_LOOKUP = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}
_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s*time\s*:\s*(\S*)\s*$", re.IGNORECASE)
MAX_VALUE = checks.MAX_MOCAP_VALUE
FRAME_TIME_RANGE = (1.0 / checks.FPS_RANGE[1], 1.0 / checks.FPS_RANGE[0])
_WRITE_FRAMES = 4096  # MOTION lines formatted at a time by write_bvh


@dataclass(frozen=True, eq=False)
class BvhFile:
    """The contents of a BVH file, raw.

    skeleton: joints in file order (parents first), End Sites as joints named ``<parent>_end``.
    channels: per joint, its channel names in file order, e.g. ("Zrotation", "Xrotation",
    "Yrotation"); () for End Sites.
    values: (n_frames, n_channels) float64 MOTION numbers, columns in file order.
    frame_time: seconds per frame.
    path: the file it came from ("<string>" or a caller's label when parsed from text).
    """

    skeleton: Skeleton
    channels: tuple[tuple[str, ...], ...]
    values: np.ndarray
    frame_time: float
    path: str = "<string>"

    def __post_init__(self) -> None:
        channels = tuple(tuple(c) for c in self.channels)
        values = np.asarray(self.values, dtype=np.float64)
        n = self.skeleton.n_joints
        if len(channels) != n:
            raise InputError(f"expected channels for {n} joints, got {len(channels)}")
        for names in channels:
            bad = [c for c in names if c not in _CHANNEL_LOOKUP.values()]
            if bad:
                raise InputError(f"expected BVH channel names, got {bad}")
        n_channels = sum(len(c) for c in channels)
        if values.ndim != 2 or values.shape[1] != n_channels:
            raise InputError(
                f"expected values of shape (n_frames, {n_channels}), got {values.shape}"
            )
        if not (np.isfinite(self.frame_time) and self.frame_time > 0):
            raise InputError(f"expected a positive frame time, got {self.frame_time}")
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "frame_time", float(self.frame_time))
        object.__setattr__(self, "path", str(self.path))

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    def column_slices(self) -> list[slice]:
        """The columns of ``values`` that belong to each joint, one slice per joint."""
        stops = np.cumsum([len(c) for c in self.channels])
        starts = stops - np.array([len(c) for c in self.channels])
        return [slice(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]

    def subset(self, names) -> "BvhFile":
        """The file cut down to the joints ``names`` and their ancestors, in file order.

        Every kept joint moves exactly as in the whole file (a joint's pose depends on its
        ancestors only), at the cost of the kept joints: a loader that needs 25 of iClone's 141
        joints converts those 25. Raises InputError for names not in the file.
        """
        skel = self.skeleton
        index = {n: j for j, n in enumerate(skel.names)}
        unknown = [n for n in names if n not in index]
        if unknown:
            raise InputError(
                f"{Path(self.path).name}: expected joints of the file, got unknown {unknown}"
            )
        keep = np.zeros(skel.n_joints, dtype=bool)
        for n in names:
            j = index[n]
            while j >= 0 and not keep[j]:
                keep[j] = True
                j = int(skel.parents[j])
        kept = np.flatnonzero(keep)
        new_index = np.full(skel.n_joints, -1, dtype=np.int64)
        new_index[kept] = np.arange(kept.size)
        parents = np.where(skel.parents[kept] >= 0, new_index[skel.parents[kept]], -1)
        slices = self.column_slices()
        columns = np.concatenate(
            [np.arange(slices[j].start, slices[j].stop) for j in kept] + [np.zeros(0, int)]
        )
        return BvhFile(
            Skeleton(tuple(skel.names[j] for j in kept), parents, skel.offsets[kept]),
            tuple(self.channels[j] for j in kept),
            self.values[:, columns],
            self.frame_time,
            self.path,
        )


def read_bvh(path: str | Path) -> BvhFile:
    """Read a BVH file.

    Parameters
    ----------
    path : the .bvh file.

    Returns
    -------
    BvhFile with values of shape (n_frames, n_channels), in the file's units and axes.

    Raises
    ------
    InputError if the file cannot be read or is malformed; the message names the file and line.
    """
    path = Path(path)
    problem = checks.file_problem(path)
    if problem:
        raise InputError(f"expected a readable BVH file, got {path}: {problem}")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"expected a readable BVH file, got {path}: {e.strerror or e}") from e
    return parse_bvh(text, source=str(path))


def parse_bvh(text: str, source: str = "<string>") -> BvhFile:
    """Parse the text of a BVH file; ``source`` names it in error messages and ``BvhFile.path``.

    Copes with CRLF, tabs, any channel order and subset, translation channels on any joint,
    scientific notation and MOTION rows wrapped over several lines (rows are cut by counting).
    """
    lines = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").split("\n")
    name = Path(source).name if source != "<string>" else source
    parser = _HierarchyParser(lines, name)
    motion_line = parser.parse()
    n_frames, frame_time, first_data = _parse_motion_header(lines, motion_line, name)
    n_channels = sum(len(c) for c in parser.channels)
    values = _parse_motion_values(lines, first_data, n_frames, n_channels, name)
    skeleton = Skeleton(
        names=_unique_names(parser.names, parser.is_end, parser.parents),
        parents=np.array(parser.parents),
        offsets=np.array(parser.offsets).reshape(-1, 3),
    )
    return BvhFile(skeleton, tuple(parser.channels), values, frame_time, source)


def _err(name: str, line: int, message: str) -> InputError:
    return InputError(f"{name}, line {line}: {message}")


class _HierarchyParser:
    """Walks the HIERARCHY block token by token, remembering each token's line (1-based)."""

    def __init__(self, lines: list[str], name: str) -> None:
        self.name = name
        self.tokens: list[tuple[str, int]] = []
        self.motion_line = -1
        for i, line in enumerate(lines):
            # Braces are tokens of their own even when glued on: "}}", "JOINT a{".
            words = line.replace("{", " { ").replace("}", " } ").split()
            if words and words[0].upper() == "MOTION":
                self.motion_line = i  # 0-based index into lines
                break
            self.tokens.extend((w, i + 1) for w in words)
        self.pos = 0
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.is_end: list[bool] = []
        self.joint_set: set[str] = set()  # names of the joints so far: a set keeps parsing linear

    def _next(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.tokens):
            last = self.tokens[-1][1] if self.tokens else 1
            raise _err(self.name, last, f"expected {expected}, got the end of the hierarchy")
        tok = self.tokens[self.pos]
        self.pos += 1
        return tok

    def _rest_of_line(self, line: int) -> list[str]:
        out = []
        while self.pos < len(self.tokens) and self.tokens[self.pos][1] == line:
            if self.tokens[self.pos][0] in "{}":
                break
            out.append(self.tokens[self.pos][0])
            self.pos += 1
        return out

    def parse(self) -> int:
        """Fill names/parents/offsets/channels; return the 0-based index of the MOTION line."""
        if not self.tokens or self.tokens[0][0].upper() != "HIERARCHY":
            line = self.tokens[0][1] if self.tokens else 1
            got = repr(self.tokens[0][0]) if self.tokens else "an empty file"
            raise _err(self.name, line, f"expected HIERARCHY, got {got}")
        self.pos = 1
        stack: list[tuple[int, int]] = []  # (joint index, line of its "{")
        pending: tuple[int, int] | None = None  # joint declared, waiting for "{"
        while self.pos < len(self.tokens):
            tok, line = self._next("a keyword")
            key = tok.upper()
            if pending is not None and tok != "{":
                raise _err(self.name, line, f"expected '{{' after joint declaration, got {tok!r}")
            if key in ("ROOT", "JOINT"):
                if key == "ROOT" and (stack or self.names):
                    raise _err(self.name, line, "expected one ROOT, got another")
                if key == "JOINT" and not stack:
                    raise _err(self.name, line, "expected JOINT inside a joint's braces")
                if stack and self.is_end[stack[-1][0]]:
                    raise _err(self.name, line, "expected nothing inside an End Site but OFFSET")
                words = self._rest_of_line(line)
                if not words:
                    raise _err(self.name, line, f"expected a joint name after {tok}, got none")
                pending = (self._add(" ".join(words), stack, end=False), line)
            elif key == "END":
                word, _ = self._next("Site")
                if word.upper() != "SITE":
                    raise _err(self.name, line, f"expected 'End Site', got 'End {word}'")
                if not stack:
                    raise _err(self.name, line, "expected End Site inside a joint's braces")
                pending = (self._add("", stack, end=True), line)
            elif tok == "{":
                if pending is None:
                    raise _err(self.name, line, "expected a joint declaration before '{'")
                stack.append((pending[0], line))
                pending = None
            elif tok == "}":
                if not stack:
                    raise _err(
                        self.name,
                        line,
                        "unbalanced braces: '}' without a matching '{' (expected a '{' for "
                        "every '}')",
                    )
                stack.pop()
            elif key == "OFFSET":
                self._offset(stack, line)
            elif key == "CHANNELS":
                self._channels(stack, line)
            else:
                raise _err(self.name, line, f"expected a BVH keyword, got {tok!r}")
        self._check_complete(stack, pending)
        return self.motion_line

    def _check_complete(
        self, stack: list[tuple[int, int]], pending: tuple[int, int] | None
    ) -> None:
        """InputError unless the hierarchy has a ROOT, closes every brace and ends at MOTION."""
        if self.motion_line < 0:
            last = self.tokens[-1][1]
            raise _err(self.name, last, "expected a MOTION section, got the end of the file")
        if pending is not None or stack:
            j, opened = stack[-1] if stack else pending
            raise _err(
                self.name,
                self.motion_line + 1,
                f"unbalanced braces: joint {self._label(j)} opened at line {opened} is not "
                "closed before MOTION (expected a '}' for every '{')",
            )
        if not self.names:
            raise _err(self.name, self.motion_line + 1, "expected a ROOT joint, got none")

    def _label(self, j: int) -> str:
        return (
            f"End Site of {self.names[self.parents[j]]!r}"
            if self.is_end[j]
            else repr(self.names[j])
        )

    def _add(self, name: str, stack: list[tuple[int, int]], end: bool) -> int:
        parent = stack[-1][0] if stack else -1
        line = self.tokens[self.pos - 1][1]
        if not end and name in self.joint_set:
            raise _err(self.name, line, f"expected unique joint names, got {name!r} twice")
        if len(self.names) >= checks.MAX_JOINTS:
            raise _err(self.name, line, f"expected at most {checks.MAX_JOINTS} joints, got more")
        if not end:
            self.joint_set.add(name)
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append([0.0, 0.0, 0.0])
        self.channels.append(())
        self.is_end.append(end)
        return len(self.names) - 1

    def _offset(self, stack: list[tuple[int, int]], line: int) -> None:
        if not stack:
            raise _err(self.name, line, "expected OFFSET inside a joint's braces")
        words = self._rest_of_line(line)
        if len(words) != 3:
            raise _err(self.name, line, f"expected 3 numbers after OFFSET, got {len(words)}")
        self.offsets[stack[-1][0]] = [_number(w, self.name, line) for w in words]

    def _channels(self, stack: list[tuple[int, int]], line: int) -> None:
        if not stack:
            raise _err(self.name, line, "expected CHANNELS inside a joint's braces")
        j = stack[-1][0]
        if self.is_end[j]:
            raise _err(self.name, line, "expected no CHANNELS in an End Site")
        words = self._rest_of_line(line)
        if not words or not (words[0].isascii() and words[0].isdigit()) or len(words[0]) > 3:
            got = checks.show(words[0]) if words else "nothing"
            raise _err(self.name, line, f"expected a channel count after CHANNELS, got {got}")
        count, names = int(words[0]), words[1:]
        if len(names) != count:
            raise _err(
                self.name, line, f"expected {count} channel names after CHANNELS, got {len(names)}"
            )
        canonical = []
        for c in names:
            if c.lower() not in _CHANNEL_LOOKUP:
                raise _err(
                    self.name,
                    line,
                    f"expected channel names from {POSITION_CHANNELS + ROTATION_CHANNELS}, "
                    f"got {c!r}",
                )
            canonical.append(_CHANNEL_LOOKUP[c.lower()])
        if len(set(canonical)) != len(canonical):
            raise _err(self.name, line, f"expected each channel once, got {names}")
        self.channels[j] = tuple(canonical)


def _number(word: str, name: str, line: int, bound: float = MAX_VALUE) -> float:
    try:
        x = float(word)
    except ValueError:
        raise _err(name, line, f"expected a number, got {word!r}") from None
    if not np.isfinite(x):
        raise _err(name, line, f"expected a finite number, got {word!r}")
    if abs(x) > bound:
        raise _err(name, line, f"expected a number within +-{bound:g}, got {word!r}")
    return x


def _unique_names(names: list[str], is_end: list[bool], parents: list[int]) -> tuple[str, ...]:
    """End Sites become ``<parent>_end``, with ``_2``, ``_3``... when that name is taken."""
    used = {n for n, e in zip(names, is_end, strict=True) if not e}
    next_k: dict[str, int] = {}  # per base name, the suffix to try next: linear in the End Sites
    out = list(names)
    for j, end in enumerate(is_end):
        if end:
            base = f"{out[parents[j]]}_end"
            candidate, k = base, next_k.get(base, 2)
            while candidate in used:
                candidate, k = f"{base}_{k}", k + 1
            next_k[base] = k
            used.add(candidate)
            out[j] = candidate
    return tuple(out)


def _parse_motion_header(lines: list[str], motion: int, name: str) -> tuple[int, float, int]:
    """(n_frames, frame_time, 0-based index of the first data line) after the MOTION line."""
    i = motion + 1
    found: dict[str, tuple[str, int]] = {}
    for key, regex in (("Frames", _FRAMES_RE), ("Frame Time", _FRAME_TIME_RE)):
        while i < len(lines) and not lines[i].strip():
            i += 1
        m = regex.match(lines[i]) if i < len(lines) else None
        if m is None:
            got = repr(lines[i].strip()[:40]) if i < len(lines) else "the end of the file"
            raise _err(name, min(i, len(lines) - 1) + 1, f"expected '{key}: <number>', got {got}")
        found[key] = (m.group(1), i + 1)
        i += 1
    word, line = found["Frames"]
    if not (word.isascii() and word.isdigit()):  # isdigit alone takes '²', which int refuses
        raise _err(name, line, f"expected a whole number of frames, got {checks.show(word)}")
    if word.strip("0") == "":
        raise _err(name, line, "expected at least one frame, got Frames: 0")
    try:
        n_frames = checks.digits_int(word, "Frames", 1, checks.MAX_FRAMES)
    except InputError as e:
        raise _err(name, line, str(e)) from None
    word, line = found["Frame Time"]
    frame_time = _number(word, name, line, bound=np.inf)  # its own range below
    if frame_time <= 0:
        raise _err(name, line, f"expected a positive Frame Time, got {word!r}")
    lo, hi = FRAME_TIME_RANGE
    if not lo <= frame_time <= hi:
        raise _err(
            name,
            line,
            f"expected a Frame Time in [{lo:g}, {hi:g}] s ({checks.FPS_RANGE[0]:g} to "
            f"{checks.FPS_RANGE[1]:g} frames per second), got {word!r}",
        )
    return n_frames, frame_time, i


def _parse_motion_values(
    lines: list[str], first: int, n_frames: int, n_channels: int, name: str
) -> np.ndarray:
    """The MOTION numbers as (n_frames, n_channels), cut into rows by counting."""
    block = lines[first:]
    rows = [s.split() for s in block]  # split once: the counts and the numbers both come from it
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    expected = n_frames * n_channels
    total = int(counts.sum())
    too_long = np.flatnonzero(counts > n_channels)
    if too_long.size and n_channels > 0:
        k = int(too_long[0])
        raise _err(
            name,
            first + k + 1,
            f"too many values on a frame row: expected {n_channels} channels, got {counts[k]}",
        )
    if total != expected:
        if total < expected:
            line = first + int(np.flatnonzero(counts)[-1]) + 1 if total else len(lines)
            what = "truncated MOTION block"
        else:
            line = first + int(np.searchsorted(np.cumsum(counts), expected, side="right")) + 1
            what = "too many values in the MOTION block"
        raise _err(
            name,
            line,
            f"{what}: expected {n_frames} frames x {n_channels} channels = {expected} "
            f"values, got {total}",
        )
    try:
        values = np.array(list(chain.from_iterable(rows)), dtype=np.float64)
    except ValueError:
        values = None
    bad = None
    if values is None:
        for k, words in enumerate(rows):
            for w in words:
                try:
                    float(w)
                except ValueError:
                    bad = (k, f"expected a number, got {w!r}")
                    break
            if bad:
                break
    elif not np.all(np.isfinite(values)):
        index = int(np.flatnonzero(~np.isfinite(values))[0])
        k = int(np.searchsorted(np.cumsum(counts), index, side="right"))
        bad = (k, f"expected finite numbers, got {values[index]}")
    elif np.any(np.abs(values) > MAX_VALUE):
        index = int(np.flatnonzero(np.abs(values) > MAX_VALUE)[0])
        k = int(np.searchsorted(np.cumsum(counts), index, side="right"))
        bad = (k, f"expected numbers within +-{MAX_VALUE:g}, got {values[index]:g}")
    if bad is not None:
        raise _err(name, first + bad[0] + 1, bad[1])
    return values.reshape(n_frames, n_channels)


def motion_from_bvh(bvh: BvhFile, name: str | None = None, add_offsets: bool = False) -> Motion:
    """Local rotations and translations from a BVH file's channels.

    Rotation channels compose in the order listed: "Zrotation Xrotation Yrotation" means
    R = Rz @ Rx @ Ry. Translations are the rest offsets, replaced per frame by a joint's position
    channels (each axis separately). Units and axes stay as in the file.

    Some exporters (the iClone / Character Creator files here) write position channels relative
    to the OFFSET instead: pass ``add_offsets=True`` to add them to the offsets.

    Parameters
    ----------
    bvh : a parsed file with values of shape (n_frames, n_channels).
    name : the motion's name; by default the file's stem.
    add_offsets : position channels are displacements from the rest offset, not replacements.

    Returns
    -------
    Motion with rotations (n_frames, n_joints, 4), translations (n_frames, n_joints, 3) and
    fps = 1 / frame_time.
    """
    skel = bvh.skeleton
    f, j = bvh.n_frames, skel.n_joints
    translations = np.broadcast_to(skel.offsets, (f, j, 3)).copy()
    # Joints with the same rotation axes (e.g. every "ZXY" joint) are converted in one pass.
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for joint, (names, cols) in enumerate(zip(bvh.channels, bvh.column_slices(), strict=True)):
        block = bvh.values[:, cols]
        rot = [k for k, c in enumerate(names) if c in ROTATION_CHANNELS]
        for k, c in enumerate(names):
            if c in POSITION_CHANNELS:
                axis = _AXIS[c[0]]
                base = skel.offsets[joint, axis] if add_offsets else 0.0
                translations[:, joint, axis] = base + block[:, k]
        if rot:
            joints, columns = groups.setdefault("".join(names[k][0] for k in rot), ([], []))
            joints.append(joint)
            columns.append([cols.start + k for k in rot])
    rotations = quat.identity((f, j))
    for axes, (joints, columns) in groups.items():
        rotations[:, joints] = quat.from_axis_angles(axes, np.radians(bvh.values[:, columns]))
    meta = {"source": bvh.path, "format": "bvh"}
    return Motion(skel, rotations, translations, 1.0 / bvh.frame_time, _stem(bvh, name), meta)


def _stem(bvh: BvhFile, name: str | None) -> str:
    if name is not None:
        return name
    return "" if bvh.path == "<string>" else Path(bvh.path).stem


def bvh_from_motion(
    motion: Motion, channel_order: str = "ZXY", template: BvhFile | None = None
) -> BvhFile:
    """A BvhFile holding ``motion``, ready for ``write_bvh``.

    Without a template, the root gets "X/Y/Zposition" plus three rotation channels in
    ``channel_order``; other joints get rotation channels only (their translations are taken as
    the rest offsets), and leaf joints named ``<parent>_end`` become End Sites (no channels).
    With a template (same joint names), its channel layout is used, so translation channels on
    other joints survive; each joint must have 0 or 3 rotation channels.

    Parameters
    ----------
    motion : rotations (n_frames, n_joints, 4), translations (n_frames, n_joints, 3).
    channel_order : Euler order of the rotation channels, e.g. "ZXY" (R = Rz @ Rx @ Ry).
    template : a BvhFile whose channel layout to copy.

    Returns
    -------
    BvhFile with values of shape (n_frames, n_channels), frame_time = 1 / fps and path =
    ``motion.meta["source"]`` when there is one.
    """
    skel = motion.skeleton
    if template is not None:
        if template.skeleton.names != skel.names:
            raise InputError(
                f"expected a template with joints {list(skel.names)}, "
                f"got {list(template.skeleton.names)}"
            )
        channels = template.channels
    else:
        channels = _default_channels(skel, channel_order)
    values = _channel_values(motion, channels)
    source = str(motion.meta.get("source", "<string>"))
    return BvhFile(skel, tuple(channels), values, 1.0 / motion.fps, source)


def _default_channels(skel: Skeleton, channel_order: str) -> list[tuple[str, ...]]:
    """Channels per joint without a template: the root's position and rotation, rotations on
    the other joints, none on leaves named ``<parent>_end`` (End Sites)."""
    order = channel_order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise InputError(f"expected channel_order a permutation of 'XYZ', got {channel_order!r}")
    rot = tuple(f"{a}rotation" for a in order)
    channels = []
    for j in range(skel.n_joints):
        p = skel.parents[j]
        leaf = not skel.children(j)
        if j == 0:
            channels.append(POSITION_CHANNELS + rot)
        elif leaf and skel.names[j].startswith(f"{skel.names[p]}_end"):
            channels.append(())
        else:
            channels.append(rot)
    return channels


def _channel_values(motion: Motion, channels: Sequence[tuple[str, ...]]) -> np.ndarray:
    """(n_frames, n_channels) channel values: positions in the motion's units, Euler angles in
    degrees in each joint's channel order."""
    skel = motion.skeleton
    columns = []
    for j, names in enumerate(channels):
        rot = [c for c in names if c in ROTATION_CHANNELS]
        if len(rot) not in (0, 3):
            raise InputError(
                f"expected 0 or 3 rotation channels per joint, got {len(rot)} on {skel.names[j]!r}"
            )
        euler = quat.to_euler(motion.rotations[:, j], "".join(c[0] for c in rot)) if rot else None
        for c in names:
            if c in POSITION_CHANNELS:
                columns.append(motion.translations[:, j, _AXIS[c[0]]])
            else:
                columns.append(euler[:, rot.index(c)])
    return np.stack(columns, axis=1) if columns else np.zeros((motion.n_frames, 0))


def write_bvh(path: str | Path, bvh: BvhFile, precision: int = 6) -> None:
    """Write ``bvh`` as a BVH file, numbers with ``precision`` decimals.

    Joints are written depth first (children in index order); reading the file back gives that
    order. A joint without channels and children is written as an End Site.

    Parameters
    ----------
    path : the .bvh file to write.
    bvh : values of shape (n_frames, n_channels).
    precision : decimals for offsets and MOTION values.
    """
    skel = bvh.skeleton
    fmt = f"{{:.{int(precision)}f}}"
    slices = bvh.column_slices()
    out = ["HIERARCHY"]
    order: list[int] = []

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        kids = skel.children(j)
        end = not kids and not bvh.channels[j] and j != 0
        head = "End Site" if end else ("ROOT " if j == 0 else "JOINT ") + skel.names[j]
        out.append(pad + head)
        out.append(pad + "{")
        out.append(pad + "\tOFFSET " + " ".join(fmt.format(x) for x in skel.offsets[j]))
        if not end:
            order.append(j)
            names = bvh.channels[j]
            out.append(pad + f"\tCHANNELS {len(names)}" + "".join(" " + c for c in names))
        for c in kids:
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    cols = np.concatenate([np.arange(slices[j].start, slices[j].stop) for j in order])
    cols = cols.astype(np.int64)
    out += ["MOTION", f"Frames: {bvh.n_frames}", f"Frame Time: {bvh.frame_time!r}"]
    row = " ".join([f"%.{int(precision)}f"] * len(cols))
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(out) + "\n")
        for start in range(0, bvh.n_frames, _WRITE_FRAMES):  # a long clip's text never whole
            values = bvh.values[start : start + _WRITE_FRAMES][:, cols]
            f.write("".join(row % tuple(r) + "\n" for r in values))
