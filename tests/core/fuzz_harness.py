"""The machinery of the fuzz suite (tests/core/test_fuzz.py): hostile values, JSON and text
mutations as Hypothesis strategies, the sanity of accepted results and the classification of one
case (clean error, unclear error, crash, hang, accepted or nonsense) under a time and memory
bound."""

import contextlib
import copy
import json
import math
import re
import resource
import signal

import numpy as np
from hypothesis import strategies as st

from core import checks
from core.errors import InputError
from core.formats.tracks import Tracks
from core.ingest.mocap import MAX_BODY_M

MEMORY_HEADROOM = 4 << 30  # address space a case may add before MemoryError (not the OOM killer)
BAD = ("unclear", "crash", "hang", "nonsense")


def _nested(depth: int) -> list:
    value: list = []
    for _ in range(depth):
        value = [value]
    return value


HOSTILE_VALUES = [
    0,
    -1,
    1,
    2**31,
    2**63,
    -(2**63),
    10**20,
    10**400,
    -(10**400),
    0.5,
    1e-300,
    5e-324,
    1e155,
    1e300,
    1.7976931348623157e308,
    -1e308,
    65536,
    65537,
    1e6,
    float("nan"),
    float("inf"),
    float("-inf"),
    True,
    False,
    None,
    "",
    "1",
    "30",
    "nan",
    "\u00b2",
    "\u0661\u0662",
    "head",
    [],
    [1, 2],
    [[1, 2]],
    ["x"],
    {},
    {"a": 1},
    _nested(70),
]
HOSTILE_TOKENS = [
    "nan",
    "inf",
    "-inf",
    "1e20",
    "1e308",
    "1e999",
    "1e-320",
    "-0",
    "0",
    "00000000000000000001",
    "9" * 400,
    "\u00b2",
    "\u0661\u0662",
    "\uff11\uff12",
    "",
    "{",
    "}",
    "x",
    "0x10",
    "1_000",
    "\x00",
    "\ufeff",
    "\udcff",  # written as the byte 0xff: not UTF-8
    "End",
    "ROOT",
    "100",
    "1e6",
    "-1e6",
]
HOSTILE_LINES = [
    "",
    "{",
    "}",
    "End Site",
    "JOINT x",
    "ROOT again",
    "MOTION",
    "Frames: 99999999999",
    "Frames: 0",
    "Frame Time: 1e-9",
    "Frame Time: 100",
    "CHANNELS 9999 Xrotation",
    "OFFSET 1e20 0 0",
    ":bonedata",
    "begin",
    "end",
    "1",
    "root 0 0 0 0 0 0",
    "lfemur 1e300 0 0",
    '{"people": []}',
]
FACTORS = [0, 1e-300, 1e-6, -1, 1e6, 1e300, 2**63]


# --- mutations ------------------------------------------------------------------------------


def _paths(obj, prefix=()) -> list[tuple]:
    """Every node of a parsed JSON value, as key/index paths (the root is ())."""
    out, stack = [], [(prefix, obj)]
    while stack:
        path, node = stack.pop()
        out.append(path)
        if isinstance(node, dict):
            stack += [(path + (k,), v) for k, v in node.items()]
        elif isinstance(node, list):
            stack += [(path + (i,), v) for i, v in enumerate(node)]
    return sorted(out, key=lambda p: [str(x) for x in p])


def _get(obj, path):
    for k in path:
        obj = obj[k]
    return obj


def _map_numbers(node, f):
    if isinstance(node, list):
        return [_map_numbers(x, f) for x in node]
    if isinstance(node, dict):
        return {k: _map_numbers(v, f) for k, v in node.items()}
    if checks.is_number(node) and not isinstance(node, bool):
        try:
            return f(node)
        except (OverflowError, ValueError):
            return node
    return node


def _first_point(node):
    """The first list of numbers under ``node`` (a point), or None."""
    stack = [node]
    while stack:
        x = stack.pop(0)
        if isinstance(x, list) and x and all(checks.is_number(v) for v in x):
            return x
        if isinstance(x, list):
            stack += x
        elif isinstance(x, dict):
            stack += list(x.values())
    return None


def _collapse(node, point):
    if isinstance(node, list) and node and all(checks.is_number(v) for v in node):
        return list(point) if len(node) == len(point) else node
    if isinstance(node, list):
        return [_collapse(x, point) for x in node]
    if isinstance(node, dict):
        return {k: _collapse(v, point) for k, v in node.items()}
    return node


def mutate_json(obj, mutations, prefix=()):
    """``obj`` (a parsed JSON value, copied) with the mutations applied in turn; paths are
    chosen among the nodes under ``prefix`` when there are any."""
    obj = copy.deepcopy(obj)
    for op, where, value, factor in mutations:
        paths = [p for p in _paths(obj) if p[: len(prefix)] == prefix] or _paths(obj)
        path = paths[where % len(paths)]
        node = _get(obj, path)
        parent = _get(obj, path[:-1]) if path else None

        def put(new, path=path, parent=parent):
            nonlocal obj
            if path:
                parent[path[-1]] = new
            else:
                obj = new

        if op == "set":
            put(copy.deepcopy(value))
        elif op == "delete" and path:
            del parent[path[-1]]
        elif op == "duplicate":
            if isinstance(parent, list):
                parent.insert(path[-1], copy.deepcopy(node))
            elif isinstance(node, list) and node:
                node.append(copy.deepcopy(node[-1]))
        elif op == "truncate" and isinstance(node, list):
            del node[len(node) // 2 :]
        elif op == "add_key" and isinstance(node, dict):
            node[f"zz_{where % 7}"] = copy.deepcopy(value)
        elif op == "scale":
            put(_map_numbers(node, lambda v, f=factor: v * f))
        elif op == "collapse":
            point = _first_point(node)
            if point is not None:
                put(_collapse(node, point))
    return obj


json_mutations = st.lists(
    st.tuples(
        st.sampled_from(["set"] * 4 + ["delete", "duplicate", "truncate", "add_key"])
        | st.sampled_from(["scale", "collapse"]),
        st.integers(0, 10**9),
        st.sampled_from(HOSTILE_VALUES)
        | st.integers(-(10**30), 10**30)
        | st.floats(allow_nan=True, allow_infinity=True)
        | st.text(max_size=6)
        | st.lists(st.floats(-1e4, 1e4), max_size=4),
        st.sampled_from(FACTORS),
    ),
    min_size=1,
    max_size=4,
)


def mutate_text(text: str, mutations) -> str:
    """``text`` with line and token mutations applied in turn."""
    lines = text.split("\n")
    for op, a, b, token, line in mutations:
        n = max(len(lines), 1)
        i, j = a % n, b % n
        if op == "token" and lines:
            parts = re.split(r"(\s+)", lines[i])
            words = [k for k, w in enumerate(parts) if w and not w.isspace()]
            if words:
                parts[words[b % len(words)]] = token
                lines[i] = "".join(parts)
        elif op == "delete_line" and lines:
            del lines[i]
        elif op == "dup_line" and lines:
            lines.insert(i, lines[i])
        elif op == "swap" and lines:
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "truncate":
            joined = "\n".join(lines)
            lines = joined[: a % (len(joined) + 1)].split("\n")
        elif op == "insert_line":
            lines.insert(i, line)
        elif op == "insert_char" and lines:
            s = lines[i]
            k = b % (len(s) + 1)
            lines[i] = s[:k] + token[:1] + s[k:]
        elif op == "nest" and lines:
            lines[i] = "[" * 100_000 + lines[i] + "]" * 100_000
        elif op == "replace_all":
            lines = [line, token]
    return "\n".join(lines)


text_mutations = st.lists(
    st.tuples(
        st.sampled_from(["token"] * 5 + ["delete_line", "dup_line", "swap", "truncate"])
        | st.sampled_from(["insert_line", "insert_char", "nest", "replace_all"]),
        st.integers(0, 10**9),
        st.integers(0, 10**9),
        st.sampled_from(HOSTILE_TOKENS),
        st.sampled_from(HOSTILE_LINES),
    ),
    min_size=1,
    max_size=4,
)


def to_json_text(obj) -> str:
    return json.dumps(obj, indent=1)  # NaN and Infinity as Python writes them: hostile too


# --- sanity of accepted results -------------------------------------------------------------


def tracks_problem(t: Tracks) -> str | None:
    """Why accepted tracks are nonsense, or None: points NaN or inside a margin of the image,
    frames spanning at least 1 px, sizes and rates in range, known poses in metres."""
    p = t.points
    w, h = t.image_size
    if p.ndim != 3 or p.shape[2] != 2 or not 1 <= p.shape[0] <= checks.MAX_FRAMES:
        return f"points of shape {p.shape}"
    if not (1 <= w <= checks.MAX_IMAGE_SIDE and 1 <= h <= checks.MAX_IMAGE_SIDE):
        return f"image_size {t.image_size}"
    if not 1.0 <= t.fps <= 1000.0:
        return f"fps {t.fps}"
    seen = np.isfinite(p).all(axis=-1)
    if not np.isnan(p[~seen]).all():
        return "infinite points"
    q = p[seen]
    if q.size and not ((q >= [-w, -h]) & (q <= [2 * w, 2 * h])).all():
        return f"points out to {np.abs(q).max():g} px"
    for frame, s in zip(p, seen, strict=True):
        if s.sum() >= 2 and checks.extent(frame) < checks.MIN_EXTENT_PX:
            return "a frame of coincident points"
    if t.known_positions is not None:
        k = t.known_positions
        if k.shape != (len(t.known_frames), 19, 3) or not np.isfinite(k).all():
            return "known positions not finite (n, 19, 3)"
        if np.abs(k).max() > checks.MAX_METRES:
            return f"known positions at {np.abs(k).max():g} m"
    return None


def clip_problem(clip) -> str | None:
    """Why an accepted clip is nonsense, or None: (F, 19, 3) finite metres (F >= 1: 2 frames at
    120 Hz are 1 at 30), within 10 km and its joints within 5 m of the pelvis, at 30 frames per
    second."""
    p = clip.positions
    if p.ndim != 3 or p.shape[1:] != (19, 3) or not 1 <= p.shape[0] <= checks.MAX_FRAMES:
        return f"positions of shape {p.shape}"
    if not np.isfinite(p).all() or np.abs(p).max() > checks.MAX_METRES:
        return f"positions out to {np.nanmax(np.abs(p)):g} m"
    if np.linalg.norm(p - p[:, :1], axis=-1).max() > MAX_BODY_M:
        return "a joint over 5 m from the pelvis"
    if clip.fps != 30.0:
        return f"fps {clip.fps}"
    return None


def markers_problem(m) -> str | None:
    w, h = m.image_size
    p = m.points
    if p.shape != (len(m.joint_names), 2) or not np.isfinite(p).all():
        return f"points of shape {p.shape}"
    if (p < 0).any() or (p[:, 0] > w).any() or (p[:, 1] > h).any():
        return "a marker outside the frame"
    if len(p) >= 2 and checks.extent(p) < checks.MIN_EXTENT_PX:
        return "coincident markers"
    sizes = (m.frame, m.pattern_size, m.search_size)
    if max(sizes) > checks.MAX_FRAMES or min(sizes) < 0:
        return f"frame or sizes {sizes}"
    return None


# --- running one case -----------------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the alarm: a BaseException, so that no ``except Exception`` stops it."""


def _on_alarm(signum, frame):
    raise _Hang


def classify(run, names: tuple[str, ...], bound_s: float) -> tuple[str, str]:
    """(outcome, detail) of ``run()``, which returns a problem string or None.

    A clean error is an InputError of one line that says "expected" and names one of ``names``
    (the files involved; none for in-memory input)."""
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, bound_s)
    try:
        problem = run()
    except _Hang:
        return "hang", f"over {bound_s:g} s"
    except InputError as e:
        message = str(e)
        named = not names or any(n in message for n in names)
        if "\n" in message or "expected" not in message or not named:
            return "unclear", message[:300]
        return "clean error", message
    except (Exception, SystemExit) as e:
        return "crash", f"{type(e).__name__}: {str(e)[:300]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    return ("nonsense", problem) if problem else ("accepted", "")


@contextlib.contextmanager
def memory_bound():
    """A case asking for gigabytes gets MemoryError (counted as a crash), not the OOM killer."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/status") as f:
        size = next(int(s.split()[1]) * 1024 for s in f if s.startswith("VmSize:"))
    limit = size + MEMORY_HEADROOM
    resource.setrlimit(resource.RLIMIT_AS, (limit if hard < 0 else min(limit, hard), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def result_problem(
    positions: np.ndarray, rotations: np.ndarray, residual: np.ndarray
) -> str | None:
    """Why a solver's result is nonsense, or None: finite metres within 10 km, each body within
    5 m of its root, unit quaternions, finite residuals where any."""
    if not np.isfinite(positions).all() or np.abs(positions).max() > checks.MAX_METRES:
        return f"positions out to {np.nanmax(np.abs(positions)):g} m"
    if np.linalg.norm(positions - positions[..., :1, :], axis=-1).max() > MAX_BODY_M:
        return "a joint over 5 m from the root"
    if not np.allclose(np.linalg.norm(rotations, axis=-1), 1.0, atol=1e-6):
        return "rotations that are not unit quaternions"
    if np.isinf(residual).any() or np.isnan(residual).all():
        return f"residuals {residual[:4]}"
    return None


# --- knowledge-base folders -----------------------------------------------------------------

ARRAY_OPS = [
    "cut",
    "cut header",
    "empty",
    "text",
    "float64",
    "int64",
    "object",
    "bool",
    "complex",
    "fortran",
    "drop column",
    "add row",
    "flatten",
    "transpose",
    "value",
    "folder",
    "missing",
    "broken link",
]
ARRAY_VALUES = [np.nan, np.inf, -np.inf, 1e30, -1, 2**40, 0, 1e-300]


def mutate_array(path, op: str, a: int, token: str) -> None:
    """Damage the ``.npy`` file at ``path`` by ``op``; ``a`` picks a place or a value."""
    data = path.read_bytes()
    if op in ("cut", "cut header", "empty", "text", "folder", "missing", "broken link"):
        path.unlink()
        if op == "cut":
            path.write_bytes(data[: a % max(len(data), 1)])
        elif op == "cut header":
            path.write_bytes(data[: a % 128])
        elif op == "empty":
            path.write_bytes(b"")
        elif op == "text":
            path.write_bytes(data[:10] + token.encode("utf-8", "surrogateescape") + data[10:])
        elif op == "folder":
            path.mkdir()
        elif op == "broken link":
            path.symlink_to(path.with_name("gone"))
        return
    x = np.load(path)
    if op in ("float64", "int64", "object", "bool", "complex"):
        with np.errstate(all="ignore"):
            x = x.astype(op if op != "int64" else np.int64)
    elif op == "fortran":
        x = np.asfortranarray(x)
    elif op == "drop column" and x.ndim and x.shape[-1] > 0:
        x = x[..., :-1]
    elif op == "add row":
        x = np.concatenate([x, x[:1]]) if x.ndim and len(x) else x
    elif op == "flatten":
        x = x.ravel()
    elif op == "transpose":
        x = x.T
    elif op == "value" and x.size:
        x = x.astype(np.float64) if x.dtype.kind in "iu" and a % 2 else x.copy()
        with np.errstate(all="ignore"):
            x.flat[a % x.size] = ARRAY_VALUES[a % len(ARRAY_VALUES)]
    np.save(path, x, allow_pickle=True)


def kb_problem(kb) -> str | None:
    """Why a loaded knowledge base is nonsense, or None: its arrays of the shapes its meta
    implies, positions finite within 10 m of the root, unit rotations, finite cameras, a summary
    that is JSON, and a retrieval whose distances are finite."""
    from core.knowledge.retrieval import Retriever

    n, j = kb.n_poses, len(kb.joint_names)
    if kb.positions.shape != (n, j, 3) or kb.rotations.shape != (n, j, 4):
        return f"positions {kb.positions.shape}, rotations {kb.rotations.shape}"
    if sum(c["n_frames"] for c in kb.clips) != n or len(kb.clip_of_pose) != n:
        return "clips that do not add up to the poses"
    p = np.asarray(kb.positions, dtype=np.float64)
    if not np.isfinite(p).all() or np.abs(p).max() > 10.0:
        return f"positions out to {np.nanmax(np.abs(p)):g} m"
    q = np.linalg.norm(np.asarray(kb.rotations, dtype=np.float64), axis=-1)
    if not np.allclose(q, 1.0, atol=1e-3):
        return "rotations that are not unit quaternions"
    if not np.isfinite(kb.cameras).all():
        return "non-finite cameras"
    json.dumps(kb.info(), allow_nan=False)
    for name, joints in kb.feature_joints.items():
        if kb.features[name].shape != (n * kb.n_cameras, 2 * len(joints)):
            return f"features {name} of shape {kb.features[name].shape}"
    name = next(iter(kb.features))
    r = Retriever(kb, name)
    rng = np.random.default_rng(0)
    nb = r.query(rng.normal(size=(2, len(r.joints), 2)), min(8, r.n_rows))
    if not np.isfinite(nb.distances).all() or (nb.poses >= n).any() or (nb.poses < 0).any():
        return "a retrieval with non-finite distances or poses out of range"
    return None


# --- TOML presets ---------------------------------------------------------------------------


def _toml_key(k: object) -> str:
    k = str(k)
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return {"nan": "nan", "inf": "inf", "-inf": "-inf"}.get(repr(v), repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return "{}"  # None: TOML has no null


def to_toml_text(obj: object) -> str:
    """A parsed TOML value written back: top-level keys, then one [table] per dict value (its
    own dicts inline); anything but a dict at the top is written bare (not TOML)."""
    if not isinstance(obj, dict):
        return _toml_value(obj)
    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}" for k, v in obj.items() if not isinstance(v, dict)
    ]
    for k, v in obj.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_key(k)}]")
            lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in v.items()]
    return "\n".join(lines) + "\n"


def _finite(x: object, most: float = 1e12) -> bool:
    return isinstance(x, bool) or not checks.is_number(x) or (math.isfinite(x) and abs(x) <= most)


def solver_config_problem(c) -> str | None:
    """Why an accepted video-solver config is nonsense, or None: every number finite (within
    1e12), counts within their bounds, weights >= 0."""
    from dataclasses import asdict

    d = asdict(c)
    for k, v in {**d, **d.pop("weights")}.items():
        if not _finite(v):
            return f"{k} = {v!r}"
    if not (1 <= c.k <= checks.MAX_NEIGHBOURS and 1 <= c.k_hat <= checks.MAX_NEIGHBOURS):
        return f"k {c.k}, k_hat {c.k_hat}"
    if not (1 <= c.window <= 1000 and 1 <= c.max_nfev <= 1000 and c.stream_frames >= 1):
        return f"window {c.window}, max_nfev {c.max_nfev}, stream_frames {c.stream_frames}"
    if min(c.weights.__dict__.values()) < 0 or c.keyframe_weight < 0:
        return "a negative weight"
    return None


def preset_problem(kind: str, value) -> str | None:
    """Why an accepted feature-set, skeleton or rig preset is nonsense, or None."""
    if kind == "features":
        for name, joints in value.items():
            if not joints or len(set(joints)) != len(joints):
                return f"feature set {name} of joints {joints}"
        return None
    for preset in value.values():
        numbers = []
        if kind == "skeleton":
            scale = preset.unit_scale
            numbers = [] if scale == "auto" else [scale]
            fps = list(preset.fps_overrides.values())
            if any(not 1 <= f <= 1000 for f in fps):
                return f"fps overrides {fps}"
        else:
            numbers = [x for p in preset.properties.values() for x in p.values()]
            numbers.append(preset.priority)
        if not all(_finite(x) for x in numbers):
            return f"numbers {numbers[:4]}"
    return None
