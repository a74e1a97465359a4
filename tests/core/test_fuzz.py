"""A fuzz suite of our own (issue 16): Hypothesis corrupts real files of every format and every
reader must answer with a clean error or a sane result.

Each case is one real file from the shared data (tests/core/hostile_data.py) with one to four
mutations: a JSON value replaced by a hostile one (integers of 400 digits, 1e308, NaN, text,
booleans, nesting 70 deep), a key or item deleted or duplicated, a list halved, every number
scaled (by 0, 1e-300, 1e300, 2^63) or collapsed onto one point; or in the text a token replaced
(``inf``, ``1e999``, ``'\u00b2'``, 400 nines), a line deleted, duplicated, swapped or inserted, the
file cut short, a character or 100,000 brackets inserted. Formats: tracks, known 3D poses, image
joints (files and the ``Tracks`` constructor the Blender bridge calls), markers, OpenPose, COCO
keypoint results, BlazePose landmarks (JSON and CSV), DeepMimic, BVH, ASF/AMC, and the command
line's paths and numbers (``synth``: inputs that are folders, broken links, devices; outputs in
missing folders or under files; numbers such as ``nan``, ``1e999``, ``-1``).

Each case is classified (tests/core/fuzz_harness.py holds the mutations, the sanity checks and
the classification): a clean error (``InputError``, one line, saying "expected", naming the
file), an unclear error (an ``InputError`` that misses one of those), a crash (any other
exception), a hang (over the per-case time bound), or accepted; an accepted result is sane when
it is finite, in range (pixels inside a margin of the image, metres within 10 km and a body within
5 m of its pelvis, 1 to 1000 frames per second) and of the documented shape. The default suite
runs a few dozen cases per format and fails on the first unclear error, crash, hang or nonsense
result; the slow run (``pytest -m slow tests/core/test_fuzz.py -s``) runs over 10,000 cases
and prints the table of counts in README.md's "Reliability" section.
"""

import contextlib
import io
import json
import os
import re
import shutil
import time
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.body.canonical import CANONICAL_JOINTS
from core.cli import main
from core.errors import InputError
from core.formats.blazepose import read_blazepose
from core.formats.coco import read_coco_keypoints
from core.formats.keypoint_files import read_keypoint_file
from core.formats.markers import read_markers
from core.formats.openpose import read_openpose
from core.formats.tracks import Tracks, read_tracks
from core.ingest.mocap import load_clip, load_library, load_skeleton_presets
from core.knowledge.features import load_feature_sets
from core.knowledge.knowledge_base import (
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
    save_knowledge_base,
)
from core.presets import PRESETS_DIR
from core.retarget.rig_map import load_rig_presets
from core.solve.image import solve_images
from core.solve.video import load_solver_config, solve_motion

from .fuzz_harness import (
    ARRAY_OPS,
    BAD,
    classify,
    clip_problem,
    json_mutations,
    kb_problem,
    markers_problem,
    memory_bound,
    mutate_array,
    mutate_json,
    mutate_text,
    preset_problem,
    result_problem,
    solver_config_problem,
    text_mutations,
    to_json_text,
    to_toml_text,
    tracks_problem,
)
from .hostile_data import (
    ASF,
    BANDAI,
    WALK,
    amc_text,
    blazepose_csv,
    blazepose_json,
    bvh_text,
    coco_results,
    deepmimic_dict,
    markers_dict,
    needs_data,
    openpose_frames,
    tracks_dict,
    write_asf_amc,
    write_openpose,
)

pytestmark = needs_data

DEFAULT_EXAMPLES = {"CLI paths": 20, "image solve": 12, "video solve": 4, "TOML presets": 30}
DEFAULT_READER = 50  # the other formats
SLOW_EXAMPLES = {"CLI paths": 600, "image solve": 500, "video solve": 250}  # the slow run
SLOW_READER = 1250
TIME_BOUND_S = {"CLI paths": 30.0, "video solve": 30.0, "image solve": 10.0, "TOML presets": 30.0}
TIME_BOUND_READER_S = 5.0

F14 = (
    "head",
    "neck",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_hip",
    "right_knee",
    "right_ankle",
)


# --- the formats ----------------------------------------------------------------------------


class Fuzz:
    """Base files, built once, and a folder for each case's files."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.count = 0
        self.tracks = tracks_dict(12, known=False)
        self.known = tracks_dict(12, known=True)
        self.photo = self._photo()
        self.markers = markers_dict()
        self.openpose = openpose_frames(4)
        self.coco = coco_results(4)
        self.blazepose = blazepose_json(4)
        self.blazepose_csv = blazepose_csv(3)
        self.deepmimic = deepmimic_dict(8)
        self.bvh = bvh_text(8)
        self.amc = amc_text(6)
        self.asf = ASF.read_text(encoding="utf-8", errors="replace")
        self.presets = load_skeleton_presets()
        self._kb = None

    @property
    def kb(self):
        """A small knowledge base (the DeepMimic walk and run and a Bandai Namco walk, F5-F14,
        30-degree camera steps), saved to ``kb_folder`` for the command line."""
        if self._kb is None:
            clips, _ = load_library([WALK, WALK.with_name("humanoid3d_run.txt"), BANDAI])
            features = ("F5", "F7", "F9", "F11", "F14")
            kb = build_knowledge_base(clips, KBSettings(az_step=30, el_step=30, features=features))
            save_knowledge_base(kb, self.folder / "kb")
            self._kb = load_knowledge_base(self.folder / "kb")
            self.solver = load_solver_config("pfv")
            self.tracks_file = self.folder / "walk.tracks.json"
            self.tracks_file.write_text(to_json_text(self.known), encoding="utf-8")
        return self._kb

    @property
    def kb_folder(self) -> Path:
        return Path(self.kb.meta["folder"])

    @property
    def small_kb(self) -> Path:
        """A saved knowledge base of the real walk alone (39 poses, F5 and F14, 90 x 45 degree
        cameras, 0.4 MB): copied and damaged by each knowledge-base case."""
        folder = self.folder / "small_kb"
        if not folder.is_dir():
            clips, _ = load_library([WALK])
            settings = KBSettings(az_step=90, el_step=45, features=("F5", "F14"))
            save_knowledge_base(build_knowledge_base(clips, settings), folder, "digest")
            self.small_meta = json.loads((folder / "meta.json").read_text())
        return folder

    @staticmethod
    def _photo() -> dict:
        """A one-image joints file: the walk's frame 0, its 14 F14 joints."""
        from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
        from core.formats.tracks import dict_from_tracks

        from .hostile_data import walk_positions

        config = SyntheticConfig(azimuth_deg=200.0, elevation_deg=5.0, joints=F14)
        t = synthesize_tracks(walk_positions()[:1], CANONICAL_JOINTS, config)
        return dict_from_tracks(t)

    def case_folder(self) -> Path:
        self.count += 1
        folder = self.folder / f"case_{self.count}"
        folder.mkdir()
        return folder

    def write(self, name: str, text: str) -> Path:
        path = self.case_folder() / name
        path.write_bytes(text.encode("utf-8", "surrogateescape"))  # '\udcff': a byte 0xff
        return path


def _case(attr: str, modes: list[str], prefix=()):
    """(base attribute, mode, JSON mutations, text mutations, path prefix) of one case; the mode
    says which mutations apply ("json", "text", and per format "array", "asf")."""
    return st.tuples(
        st.just(attr), st.sampled_from(modes), json_mutations, text_mutations, st.just(prefix)
    )


def _json_body(fz: Fuzz, case) -> str:
    attr, mode, jm, tm, prefix = case
    base = getattr(fz, attr)
    if mode == "text":
        return mutate_text(to_json_text(base), tm)
    return to_json_text(mutate_json(base, jm, prefix))


def run_tracks(fz: Fuzz, case):
    path = fz.write("walk.tracks.json", _json_body(fz, case))
    return (lambda: tracks_problem(read_tracks(path))), (path.name,)


def run_image(fz: Fuzz, case):
    if case[1] != "array":
        return run_tracks(fz, case)
    # the Blender bridge's path: arrays straight into the constructor
    d = mutate_json({"points": fz.photo["frames"], "fps": 30.0, "size": [1280, 720]}, case[2])

    d = d if isinstance(d, dict) else {"points": d}

    def run():
        fields = (d.get("points", []), F14, d.get("fps", 30.0), d.get("size", (1, 1)))
        return tracks_problem(Tracks(*fields))

    return run, ()


def run_markers(fz: Fuzz, case):
    path = fz.write("first.markers.json", _json_body(fz, case))
    return (lambda: markers_problem(read_markers(path))), (path.name,)


def run_openpose(fz: Fuzz, case):
    _, mode, jm, tm, _ = case
    frames = list(fz.openpose)
    k = jm[0][1] % len(frames)
    if mode == "text":
        frames[k] = mutate_text(to_json_text(frames[k]), tm)
    else:
        frames[k] = mutate_json(frames[k], jm)
    folder = write_openpose(fz.case_folder() / "op", frames)
    hostile = jm[0][2]
    size = (hostile, 720) if tm[0][1] % 5 == 0 else (1280, 720)  # now and then a bad argument
    fps = hostile if tm[0][1] % 7 == 0 else 30.0
    names = ("op",) + tuple(p.name for p in folder.iterdir())
    return (lambda: tracks_problem(read_openpose(folder, size, fps))), names


def _hostile_size(case) -> tuple | None:
    """Now and then a bad image size argument, now and then none (the file's, if any)."""
    _, _, jm, tm, _ = case
    k = tm[0][1] % 6
    return (jm[0][2], 720) if k == 0 else None if k == 1 else (1280, 720)


def run_coco(fz: Fuzz, case):
    path = fz.write("results.json", _json_body(fz, case))
    size = _hostile_size(case)
    return (lambda: tracks_problem(read_coco_keypoints(path, size))), (path.name,)


def run_blazepose(fz: Fuzz, case):
    if case[1] == "csv":
        path = fz.write("pose.csv", mutate_text(fz.blazepose_csv, case[3]))
    else:
        path = fz.write("pose.json", _json_body(fz, case))
    size = _hostile_size(case)
    return (lambda: tracks_problem(read_blazepose(path, size))), (path.name,)


def run_any_keypoints(fz: Fuzz, case):
    """Any keypoint file, its kind told by content (``read_keypoint_file``, as the Blender
    import): a COCO, BlazePose or tracks file, mutated."""
    _, mode, jm, tm, _ = case
    base = (fz.coco, fz.blazepose, fz.tracks)[jm[0][1] % 3]
    body = (
        mutate_text(to_json_text(base), tm)
        if mode == "text"
        else to_json_text(mutate_json(base, jm))
    )
    path = fz.write("detections.json", body)
    size = _hostile_size(case)
    return (lambda: tracks_problem(read_keypoint_file(path, size))), (path.name,)


def run_deepmimic(fz: Fuzz, case):
    path = fz.write("walk.txt", _json_body(fz, case))
    return (lambda: clip_problem(load_clip(path, presets=fz.presets))), (path.name,)


def run_bvh(fz: Fuzz, case):
    path = fz.write("walk.bvh", mutate_text(fz.bvh, case[3]))
    return (lambda: clip_problem(load_clip(path, presets=fz.presets))), (path.name,)


def run_asf_amc(fz: Fuzz, case):
    folder = fz.case_folder()
    if case[1] == "asf":
        amc = write_asf_amc(folder, fz.amc, mutate_text(fz.asf, case[3]))
    else:
        amc = write_asf_amc(folder, mutate_text(fz.amc, case[3]))
    return (lambda: clip_problem(load_clip(amc, presets=fz.presets))), (amc.name, ASF.name)


def run_image_solve(fz: Fuzz, case):
    """Image joints that the reader accepts, solved: the pose must be sane."""
    path = fz.write("photo.json", _json_body(fz, case))

    def run():
        a = solve_images(fz.kb, read_tracks(path), progress=None).arrays()
        return result_problem(a["positions"], a["rotations"], a["residual_px"])

    return run, ()  # the solver's own errors are about the joints, not the file


def run_video_solve(fz: Fuzz, case):
    """Tracks (with a known pose) that the reader accepts, solved: the motion must be sane."""
    path = fz.write("walk.tracks.json", _json_body(fz, case))

    def run():
        r = solve_motion(fz.kb, read_tracks(path), fz.solver)
        return result_problem(r.positions, r.rotations, r.residual_px)

    return run, ()  # the solver's own errors are about the tracks, not the file


def run_kb(fz: Fuzz, case):
    """A copy of a real saved knowledge base with its meta.json, one of its arrays or the folder
    itself damaged, loaded: a clean error naming the file, or a sane knowledge base."""
    _, mode, jm, tm, _ = case
    folder = fz.case_folder() / "kb"
    shutil.copytree(fz.small_kb, folder)
    meta = folder / "meta.json"
    if mode == "meta":
        meta.write_text(to_json_text(mutate_json(fz.small_meta, jm)), encoding="utf-8")
    elif mode == "meta text":
        text = mutate_text(meta.read_text(), tm)
        meta.write_bytes(text.encode("utf-8", "surrogateescape"))
    elif mode == "array":
        files = sorted(folder.glob("*.npy"))
        a = jm[0][1]
        mutate_array(
            files[a % len(files)], ARRAY_OPS[a // len(files) % len(ARRAY_OPS)], a, tm[0][3]
        )
    else:  # the folder itself is something else
        shutil.rmtree(folder)
        kind = PATH_KINDS[jm[0][1] % len(PATH_KINDS)]
        folder = _cli_path(folder.parent, kind, "kb", None)
        if kind == "file":
            folder.write_text("x")
    return (lambda: kb_problem(load_knowledge_base(folder))), (str(folder),)


TOML_BASES = {  # kind -> the real preset a case corrupts
    "solver": PRESETS_DIR / "solver" / "pfv.toml",
    "features": PRESETS_DIR / "features.toml",
    "skeleton": PRESETS_DIR / "skeletons" / "cgspeed_daz.toml",
    "rig": PRESETS_DIR / "rigs" / "mixamo.toml",
}


def run_toml(fz: Fuzz, case):
    """A real TOML preset (the pfv solver preset, the feature sets, a skeleton family, a rig
    bone map) with values or text corrupted, read through the one loader; now and then an
    accepted solver preset also solves a real 12-frame clip."""
    _, mode, jm, tm, _ = case
    kind = list(TOML_BASES)[jm[0][1] % len(TOML_BASES)]
    base = TOML_BASES[kind]
    folder = fz.case_folder()
    path = folder / base.name
    if mode == "text":
        text = mutate_text(base.read_text(encoding="utf-8"), tm)
    else:
        with open(base, "rb") as f:
            text = to_toml_text(mutate_json(tomllib.load(f), jm))
    path.write_bytes(text.encode("utf-8", "surrogateescape"))

    def run():
        if kind == "features":
            return preset_problem(kind, load_feature_sets(path))
        if kind == "skeleton":
            return preset_problem(kind, load_skeleton_presets(folder))
        if kind == "rig":
            return preset_problem(kind, load_rig_presets([folder]))
        config = load_solver_config(str(path))
        problem = solver_config_problem(config)
        if problem is None and tm[0][2] % 5 == 0:
            r = solve_motion(fz.kb, read_tracks(fz.tracks_file), config)
            problem = result_problem(r.positions, r.rotations, r.residual_px)
        return problem

    return run, (base.name,)


PATH_KINDS = ["file", "file", "file", "folder", "broken link", "missing", "under a file", "device"]
NUMBER_TEXTS = ["0", "1", "30", "-1", "nan", "inf", "-inf", "1e999", "1e-320", "1e300", "2.5"]
COMMANDS = {  # command -> (its flags that take numbers, (input, output, second output) names)
    "synth": ("--az --el --noise --drop --fps --scale --seed --image-size", ("bvh", "out")),
    "kb build": ("--fps --az-step --el-step", ("mocap", "out")),
    "solve video": ("--k --focal-px --scale", ("tracks", "out", "bvh", "kb")),
}


def _cli_path(folder: Path, kind: str, name: str, real: Path | None) -> Path:
    if kind == "file" and real is not None:
        return real
    path = folder / name
    if kind == "folder":
        path.mkdir()
    elif kind == "broken link":
        path.symlink_to(folder / "deleted")
    elif kind == "under a file":
        (folder / "a_file").write_text("x")
        path = folder / "a_file" / name
    elif kind == "device":
        path = Path(os.devnull)
    return path


cli_cases = st.tuples(
    st.sampled_from(["synth"] * 3 + ["kb build", "solve video", "solve video"]),
    st.lists(st.sampled_from(PATH_KINDS), min_size=4, max_size=4),
    st.lists(st.tuples(st.integers(0, 7), st.sampled_from(NUMBER_TEXTS)), max_size=3),
)


def run_cli(fz: Fuzz, case):
    """``synth``, ``kb build`` and ``solve video`` with hostile paths and numbers: exit 0 with
    sane outputs, or exit 2 with one line on stderr and no output written."""
    command, kinds, numbers = case
    fz.kb  # noqa: B018 (the saved knowledge base and tracks file the commands read)
    folder = fz.case_folder()
    flags, roles = COMMANDS[command]
    real = {"bvh": WALK, "mocap": WALK, "tracks": fz.tracks_file, "kb": fz.kb_folder}
    names = {
        "bvh": "walk.txt",
        "mocap": "walk.txt",
        "tracks": "t.json",
        "kb": "kb",
        "out": "out.npz" if command == "solve video" else "out.json",
        "bvh_out": "out.bvh",
    }
    paths = {}
    for role, kind in zip(roles, kinds, strict=False):
        key = "bvh_out" if (command == "solve video" and role == "bvh") else role
        paths[key] = _cli_path(folder, kind, names[key], real.get(key))
    outs = [p for k, p in paths.items() if k in ("out", "bvh_out") and p != Path(os.devnull)]
    existed = {p: p.exists() for p in outs}
    argv = command.split()
    for role, path in paths.items():
        argv += ["--bvh" if role == "bvh_out" else f"--{role}", str(path)]
    if command == "synth":
        argv += ["--az", "30", "--el", "10"]
    elif command == "kb build":
        argv += ["--az-step", "90", "--el-step", "90", "--workers", "1"]
    for k, value in numbers:
        flag = flags.split()[k % len(flags.split())]
        whole = re.fullmatch(r"-?[0-9]+", value)
        if flag in ("--seed", "--image-size", "--k") and not whole:
            continue  # argparse's own type error (usage and exit 2), not ours
        argv += [flag, value, "720"] if flag == "--image-size" else [f"{flag}={value}"]

    def run():
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(argv)
        err = stderr.getvalue()
        if code == 0:
            json.loads(stdout.getvalue())  # the summary is JSON (no NaN, no Infinity)
            return _outputs_problem(command, paths)
        if any(p.exists() != existed[p] for p in outs):
            return "an output written by a failed command"
        if code != 2:
            raise RuntimeError(f"exit {code} with {err!r}")
        raise InputError(err.removeprefix("error: ").removesuffix("\n"))  # classified

    return run, ()


def _outputs_problem(command: str, paths: dict) -> str | None:
    out = paths["out"]
    if command == "synth":
        return tracks_problem(read_tracks(out)) if out.is_file() else "exit 0, no tracks"
    if command == "kb build":
        kb = load_knowledge_base(out)
        if kb.n_poses == 0 or not np.isfinite(kb.positions).all():
            return "an empty or non-finite knowledge base"
        return None
    if not (out.is_file() and paths["bvh_out"].is_file()):
        return "exit 0 without both outputs"
    with np.load(out) as npz:
        return result_problem(npz["positions"], npz["rotations"], npz["residual_px"])


JSON_MODES = ["json"] * 4 + ["text"]
FORMATS = {
    "tracks": (_case("tracks", JSON_MODES), run_tracks),
    "known_3d": (_case("known", JSON_MODES, ("known_3d",)), run_tracks),
    "image joints": (_case("photo", ["json"] * 3 + ["text", "array", "array"]), run_image),
    "markers": (_case("markers", JSON_MODES), run_markers),
    "OpenPose": (_case("openpose", JSON_MODES), run_openpose),
    "COCO keypoints": (_case("coco", JSON_MODES), run_coco),
    "BlazePose": (_case("blazepose", JSON_MODES + ["csv", "csv"]), run_blazepose),
    "any keypoints": (_case("coco", JSON_MODES), run_any_keypoints),
    "DeepMimic": (_case("deepmimic", JSON_MODES), run_deepmimic),
    "BVH": (_case("bvh", ["text"]), run_bvh),
    "ASF/AMC": (_case("amc", ["amc"] * 3 + ["asf"]), run_asf_amc),
    "knowledge base": (
        _case("small_kb", ["meta", "meta", "meta text", "array", "array", "array", "folder"]),
        run_kb,
    ),
    "TOML presets": (_case("tracks", ["toml"] * 3 + ["text"]), run_toml),
    "CLI paths": (cli_cases, run_cli),
    "image solve": (_case("photo", JSON_MODES), run_image_solve),
    "video solve": (_case("known", JSON_MODES), run_video_solve),
}


def fuzz_format(fz: Fuzz, name: str, n_examples: int, strict: bool) -> tuple[Counter, dict]:
    """Outcome counts of ``n_examples`` generated cases of format ``name`` and the first case of
    each bad outcome; with ``strict`` the first unclear error, crash, hang or nonsense result
    fails the test (and Hypothesis shrinks it)."""
    strategy, build = FORMATS[name]
    counts: Counter = Counter()
    firsts: dict = {}
    bound = TIME_BOUND_S.get(name, TIME_BOUND_READER_S)

    @settings(
        max_examples=n_examples,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    @given(strategy)
    def one(case):
        run, names = build(fz, case)
        outcome, detail = classify(run, names, bound)
        counts[outcome] += 1
        if outcome in BAD:
            firsts.setdefault(outcome, detail)
            if strict:
                raise AssertionError(f"{name}: {outcome}: {detail}")

    with memory_bound():
        one()
    return counts, firsts


@pytest.fixture(scope="module")
def fz(tmp_path_factory) -> Fuzz:
    return Fuzz(tmp_path_factory.mktemp("fuzz"))


@pytest.mark.parametrize("name", list(FORMATS))
def test_every_reader_gives_a_clean_error_or_a_sane_result(fz, name):
    n = DEFAULT_EXAMPLES.get(name, DEFAULT_READER)
    counts, _ = fuzz_format(fz, name, n, strict=True)
    assert sum(counts.values()) >= n // 2
    assert counts["clean error"] > 0  # the mutations do reach the checks


OUTCOMES = ("clean error", "unclear", "crash", "hang", "accepted", "nonsense")


@pytest.mark.slow
def test_ten_thousand_hostile_inputs(fz):
    """Over 10,000 cases across the formats: the figures of README.md's "Reliability"."""
    rows, total, t0 = [], Counter(), time.perf_counter()
    for name in FORMATS:
        t = time.perf_counter()
        counts, firsts = fuzz_format(fz, name, SLOW_EXAMPLES.get(name, SLOW_READER), False)
        rows.append((name, counts, firsts, time.perf_counter() - t))
        total.update(counts)
    rows.append(("all", total, {}, time.perf_counter() - t0))
    print(
        "\n| format | cases | clean errors | unclear | crashes | hangs | accepted, sane | "
        "nonsense | seconds |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, c, _, seconds in rows:
        cells = " | ".join(str(c[k]) for k in OUTCOMES)
        print(f"| {name} | {sum(c.values())} | {cells} | {seconds:.0f} |")
    for name, _, firsts, _ in rows:
        for outcome, detail in firsts.items():
            print(f"{name}: first {outcome}: {detail}")
    assert sum(total.values()) >= 10_000
    assert {k: total[k] for k in BAD} == dict.fromkeys(BAD, 0)
