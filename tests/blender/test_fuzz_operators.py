"""The fuzz suite through Blender (issue 16): hostile track and marker files through the real
operators and the batch command.

The mutations are the core suite's (``tests/core/fuzz_harness.py``: JSON values replaced by
400-digit integers, 1e308, NaN, text, nesting 70 deep; keys and items deleted or duplicated;
numbers scaled by 0, 1e-300 or 1e300 or collapsed onto one point; tokens, lines, cuts and
bytes in the text) applied to a real track file and a real marker file of the DeepMimic walk
(``tests/core/hostile_data.py``). Each case runs in a fresh empty scene:

- tracks: ``pose_from_video.import_tracks`` into a 12-frame Movie Clip, then, when it imports,
  ``pose_from_video.reconstruct``;
- markers: the batch command (``cli.main``: ``reconstruct --markers``; the markers placed and
  followed by Blender's tracker, then solved and saved as a .blend).

Outcomes: a clean error (one line that says "expected"; an import's names the file; the scene as
it was, or for the command no output written), an unclear error, a crash (a traceback, an
exception that is not an operator's report, an exit code other than 0 or 2), a hang (over the
bound), accepted (the import and the solve finished) or nonsense: an accepted result whose
stored motion or action keys are not finite, beyond 10 km or with a joint over 5 m from the
pelvis (``fuzz_harness.result_problem``), or a failure that changed the scene. The default
suite runs a few cases of each; ``pytest -m slow tests/blender/test_fuzz_operators.py -s`` runs
more and prints the counts (README.md, "Reliability").
"""

import contextlib
import io
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.blender.helpers_hostile import differences, scene_state
from tests.blender.helpers_result import (
    addon,  # noqa: F401 (fixture)
    fast_settings,
    kb_cache,  # noqa: F401 (fixture)
    write_frames,
)
from tests.core.fuzz_harness import (
    json_mutations,
    mutate_json,
    mutate_text,
    result_problem,
    text_mutations,
    to_json_text,
)
from tests.core.hostile_data import markers_dict, needs_data, tracks_dict

pytestmark = [
    pytest.mark.usefixtures("addon"),
    needs_data,
]

N_FRAMES = 12
BAD = ("unclear", "crash", "hang", "nonsense")
OUTCOMES = ("clean error", "unclear", "crash", "hang", "accepted", "nonsense")
DEFAULT_EXAMPLES = {"tracks": 12, "markers": 6}
SLOW_EXAMPLES = {"tracks": 400, "markers": 100}
BOUND_S = 60.0  # a case: import, a solve of 12 frames (or tracking them), a .blend


cases = st.tuples(st.sampled_from(["json"] * 4 + ["text"]), json_mutations, text_mutations)


class Fuzz:
    """The base files, the clip's frames, and a folder per case."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.first_frame = write_frames(folder / "frames", N_FRAMES)
        self.tracks = tracks_dict(N_FRAMES, known=False)
        self.markers = markers_dict()
        self.count = 0

    def write(self, name: str, base: dict, case) -> Path:
        mode, jm, tm = case
        text = mutate_text(to_json_text(base), tm) if mode == "text" else None
        text = to_json_text(mutate_json(base, jm)) if text is None else text
        self.count += 1
        path = self.folder / f"case_{self.count}" / name
        path.parent.mkdir()
        path.write_bytes(text.encode("utf-8", "surrogateescape"))
        return path


def _fresh_scene():
    """An empty scene at the fast solver settings with the clip loaded as its active clip."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    fast_settings(bpy.context.scene)


def _report(error: RuntimeError, name: str | None) -> str:
    """The outcome of an operator's error: clean (one line, "expected", naming ``name``),
    unclear, or a crash (a traceback)."""
    text = str(error).strip()
    if "Traceback" in text or "Error: Python:" in text:
        return "crash"
    if len(text.splitlines()) != 1 or "expected" not in text or (name and name not in text):
        return "unclear"
    return "clean error"


def _result_problem(obj) -> str | None:
    """Why a new result armature is nonsense: its stored motion, and its action's keys."""
    from pose_from_video import armature

    r = armature.result_from_armature(obj)
    problem = result_problem(r.positions, r.rotations, r.residual_px)
    if problem:
        return problem
    for layer in obj.animation_data.action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    co = np.empty(2 * len(fc.keyframe_points), np.float32)
                    fc.keyframe_points.foreach_get("co", co)
                    if not np.isfinite(co).all() or np.abs(co).max() > 1e4:
                        return f"action key {fc.data_path} out to {np.nanmax(np.abs(co)):g}"
    return None


def run_tracks(fz: Fuzz, case) -> tuple[str, str]:
    """import_tracks, then reconstruct when the import finished."""
    import bpy

    path = fz.write("hostile.tracks.json", fz.tracks, case)
    _fresh_scene()
    clip = bpy.data.movieclips.load(str(fz.first_frame))
    bpy.context.scene.active_clip = clip
    before = scene_state()
    try:
        bpy.ops.pose_from_video.import_tracks("EXEC_DEFAULT", True, filepath=str(path))
    except RuntimeError as e:
        changed = differences(before, scene_state())
        outcome = _report(e, path.name)
        return ("nonsense", f"import changed {changed[:2]}") if changed else (outcome, str(e))
    before = scene_state()
    objects = set(bpy.data.objects.keys())
    try:
        bpy.ops.pose_from_video.reconstruct("EXEC_DEFAULT", True)
    except RuntimeError as e:
        changed = differences(before, scene_state())
        outcome = _report(e, None)
        return ("nonsense", f"reconstruct changed {changed[:2]}") if changed else (outcome, str(e))
    (new,) = set(bpy.data.objects.keys()) - objects
    problem = _result_problem(bpy.data.objects[new])
    return ("nonsense", problem) if problem else ("accepted", "")


def run_markers(fz: Fuzz, case) -> tuple[str, str]:
    """The batch command with --markers: exit 0 and a sane result, or exit 2, one line and no
    output."""
    import bpy

    from pose_from_video import armature, cli
    from pose_from_video.video import kb

    path = fz.write("hostile.markers.json", fz.markers, case)
    out = path.with_name("result.blend")
    saved_kb = kb.kb_location(bpy.context)[1]  # the session's, of the add-on's library
    argv = ["reconstruct", "--clip", str(fz.first_frame), "--markers", str(path)]
    argv += ["--kb", str(saved_kb)]
    argv += ["--out", str(out), "--preset", "ch4", "--k", "64"]
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(argv)
    lines = stderr.getvalue().strip().splitlines()
    errors = [line for line in lines if line.startswith("error")]
    if code == 2:
        if out.exists():
            return "nonsense", "an output written by a failed command"
        ok = len(errors) == 1 and "expected" in errors[0] and "Traceback" not in stderr.getvalue()
        return ("clean error" if ok else "unclear"), errors[-1] if errors else lines[-1:]
    if code != 0:
        return "crash", f"exit {code}: {lines[-1:]}"
    bpy.ops.wm.open_mainfile(filepath=str(out))
    results = [o for o in bpy.data.objects if armature.is_result_armature(o)]
    if len(results) != 1:
        return "nonsense", f"{len(results)} result armatures"
    problem = _result_problem(results[0])
    return ("nonsense", problem) if problem else ("accepted", "")


RUNS = {"tracks": run_tracks, "markers": run_markers}


def fuzz(fz: Fuzz, name: str, n_examples: int, strict: bool) -> tuple[Counter, dict]:
    """Outcome counts of ``n_examples`` cases of ``name`` and the first of each bad outcome;
    with ``strict`` the first bad one fails the test (and Hypothesis shrinks it)."""
    counts: Counter = Counter()
    firsts: dict = {}

    @settings(
        max_examples=n_examples,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    @given(cases)
    def one(case):
        t0 = time.perf_counter()
        try:
            outcome, detail = RUNS[name](fz, case)
        except Exception as e:  # noqa: BLE001 (every other exception is the finding)
            outcome, detail = "crash", f"{type(e).__name__}: {str(e)[:300]}"
        if outcome != "crash" and time.perf_counter() - t0 > BOUND_S:
            outcome, detail = "hang", f"over {BOUND_S:g} s"
        counts[outcome] += 1
        if outcome in BAD:
            firsts.setdefault(outcome, detail)
            if strict:
                raise AssertionError(f"{name}: {outcome}: {detail}")

    one()
    return counts, firsts


@pytest.fixture(scope="module")
def fz(tmp_path_factory) -> Fuzz:
    return Fuzz(tmp_path_factory.mktemp("fuzz_blender"))


@pytest.mark.parametrize("name", list(RUNS))
def test_hostile_files_through_the_operators(fz, name):
    counts, _ = fuzz(fz, name, DEFAULT_EXAMPLES[name], strict=True)
    print(name, dict(counts))
    assert sum(counts.values()) >= DEFAULT_EXAMPLES[name] // 2
    assert counts["clean error"] > 0  # the mutations do reach the checks


@pytest.mark.slow
def test_many_hostile_files_through_the_operators(fz):
    """The figures of README.md's "Reliability" (Blender)."""
    rows, total = [], Counter()
    for name in RUNS:
        t = time.perf_counter()
        counts, firsts = fuzz(fz, name, SLOW_EXAMPLES[name], strict=False)
        rows.append((name, counts, firsts, time.perf_counter() - t))
        total.update(counts)
    print("\n| input | cases | " + " | ".join(OUTCOMES) + " | seconds |")
    print("|---|" + "---:|" * (len(OUTCOMES) + 2))
    for name, c, _, seconds in rows:
        cells = " | ".join(str(c[k]) for k in OUTCOMES)
        print(f"| {name} | {sum(c.values())} | {cells} | {seconds:.0f} |")
    for name, _, firsts, _ in rows:
        for outcome, detail in firsts.items():
            print(f"{name}: first {outcome}: {detail}")
    print(json.dumps({k: total[k] for k in OUTCOMES}))
    assert {k: total[k] for k in BAD} == dict.fromkeys(BAD, 0)
