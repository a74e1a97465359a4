"""Every operator of the add-on fed hostile input (issue 16): one report, the scene as it was,
no undo step.

Each case builds a scene (a 30-frame Movie Clip with the tracks of a held-out walk, a result
armature, the animator's rig, ...), breaks one thing the way a hostile or careless user would —
a corrupt or hostile track file, OpenPose folder, marker position, known pose, stored result,
knowledge-base cache or MoCap library, a clip whose frames are gone, markers on one pixel, a
one-frame clip, an armature without bones or with no hips, an output path that is a folder or
under a file or too long — and runs the operator as the UI does (``EXEC_DEFAULT`` with an undo
push). It must:

- give one report, a line naming the file or the property and saying what was expected (an
  operator's error report reaches a script as a RuntimeError carrying it; no traceback);
- leave the scene as it was (``helpers_hostile.scene_state``: objects, actions and every key,
  bones, every marker of every clip track, custom properties, frame range, active object);
- push no undo step (``helpers_hostile.undo_steps_of``, measured by undoing headless; the same
  measurement counts one step for the successful operators of ``test_one_undo_step_each``).

The cases marked "(was ...)" crashed or were accepted before these fixes.
"""

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.blender.helpers_hostile import differences, scene_state, undo_steps_of
from tests.blender.helpers_result import (
    F5,
    N_FRAMES,
    addon,  # noqa: F401 (fixture)
    fast_settings,
    kb_cache,  # noqa: F401 (fixture)
    movie_clip,
    synthetic_tracks,
    user_rig,
    write_frames,
)

pytestmark = pytest.mark.usefixtures("addon")


# --- scenes ---------------------------------------------------------------------------------


class Scene:
    """What a case builds on: a folder, the clip, and lazily a result armature and a rig."""

    def __init__(self, folder: Path, scene):
        self.folder = folder
        self.scene = scene
        self.tracks = synthetic_tracks()
        self.clip = movie_clip(folder / "frames", self.tracks)
        scene.frame_start, scene.frame_end = 1, N_FRAMES
        (folder / "a_file").write_text("not a folder\n")

    def write(self, name: str, content) -> str:
        path = self.folder / name
        path.write_text(content if isinstance(content, str) else json.dumps(content))
        return str(path)

    def tracks_dict(self) -> dict:
        from core.formats.tracks import dict_from_tracks

        return dict_from_tracks(self.tracks)

    def result(self):
        """A result armature from the walk (the retarget tests' helper), active and selected."""
        import bpy

        from tests.blender.helpers_retarget import result_armature, walk_result

        obj = result_armature(walk_result(N_FRAMES))
        bpy.context.view_layer.objects.active = obj
        obj.select_set(True)
        return obj

    def coincident_markers(self) -> None:
        for track in self.clip.tracking.tracks:
            for marker in track.markers:
                marker.co = (0.3, 0.3)

    def remove_frames(self, *names: str) -> None:
        for name in names:
            (self.folder / "frames" / name).unlink()

    def photo(self):
        """A one-image clip (Pose from Image), the scene's clip."""
        import bpy

        clip = bpy.data.movieclips.load(str(write_frames(self.folder / "photo", 1)))
        self.scene.active_clip = clip
        self.scene.frame_current = 1
        return clip


def _ops():
    import bpy

    return bpy.ops.pose_from_video


def _prefs():
    import bpy

    return bpy.context.preferences.addons["pose_from_video"].preferences


# Each case: (setup(s) -> (operator name, keyword arguments), expected report (regex)).


def _import(path_of):
    return lambda s: ("import_tracks", {"filepath": path_of(s)})


def _hostile_tracks(change):
    def path(s):
        d = s.tracks_dict()
        change(d)
        return s.write("hostile.json", d)

    return _import(path)


def _deep(d):
    nested = 0.0
    for _ in range(70):
        nested = [nested]
    d["meta"] = {"x": nested}


def _with_known_property(text):
    def setup(s):
        s.clip["pose_from_video_known_3d"] = text
        return "reconstruct", {}

    return setup


def _cache_meta(text):
    """The cached knowledge base of the preferences' library with its meta.json replaced."""

    def setup(s):
        import bpy

        from pose_from_video.video import kb

        cache = s.folder / "cache"
        shutil.copytree(_prefs().kb_cache_dir, cache)
        _prefs().kb_cache_dir = str(cache)
        _, folder, _ = kb.kb_location(bpy.context, F5)
        (folder / "meta.json").write_text(text)
        kb.forget()
        return "reconstruct", {}

    return setup


def _saved_meta(text):
    """The scene's Knowledge Base folder a copy of the cached one with its meta.json replaced
    (a saved folder is loaded as it is, never rebuilt)."""

    def setup(s):
        import bpy

        from pose_from_video.video import kb

        _, folder, _ = kb.kb_location(bpy.context, F5)
        saved = s.folder / "saved_kb"
        shutil.copytree(folder, saved)
        (saved / "meta.json").write_text(text)
        s.scene.pose_from_video.kb_path = str(saved)
        kb.forget()
        return "reconstruct", {}

    return setup


def _library(make):
    def setup(s):
        library = s.folder / "library"
        library.mkdir()
        make(s, library)
        _prefs().mocap_dirs = str(library)
        _prefs().kb_cache_dir = str(s.folder / "new_cache")
        return "build_kb", {}

    return setup


def _broken_files(s, library):
    (library / "cut.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n")
    (library / "huge.bvh").write_text("HIERARCHY\nROOT Hips\n{\nOFFSET 1e400 0 0\n}\n")
    (library / "gone.bvh").symlink_to(s.folder / "nowhere.bvh")


def _openpose(make):
    def setup(s):
        folder = s.folder / "openpose"
        folder.mkdir()
        make(folder)
        return "import_openpose", {"directory": str(folder)}

    return setup


def _nan_keypoints(folder):
    for t in range(N_FRAMES):
        people = [{"pose_keypoints_2d": [float("nan")] * 75}]
        (folder / f"c_{t:012d}_keypoints.json").write_text(json.dumps({"people": people}))


def _track(frame=1, missing=(), method="BLENDER"):
    def setup(s):
        s.remove_frames(*missing)
        s.scene.frame_current = frame
        if method == "PRIOR":
            return "track_prior", {}
        return "track", {"method": method}

    return setup


def _export(op, name):
    def setup(s):
        s.result()
        paths = {
            "folder": str(s.folder),
            "under a file": str(s.folder / "a_file" / f"r.{op}"),
            "no folder": str(s.folder / "missing" / f"r.{op}"),
            "too long": str(s.folder / ("x" * 300 + f".{op}")),
        }
        return f"export_{op}", {"filepath": paths[name]}

    return setup


def _stored_result(op, change):
    def setup(s):
        from pose_from_video import armature

        obj = s.result()
        change(obj, armature)
        if op == "retarget":
            settings = s.scene.pose_from_video_retarget
            settings.source, settings.target = obj, _mixamo()
            return "retarget", {}
        return f"export_{op}", {"filepath": str(s.folder / f"r.{op}")}

    return setup


def _mixamo():
    from tests.blender.helpers_retarget import add_user_animation, mixamo_rig

    rig = mixamo_rig()
    add_user_animation(rig)
    return rig


def _no_bones(op):
    def setup(s):
        import bpy

        obj = bpy.data.objects.new("Bare", bpy.data.armatures.new("Bare"))
        s.scene.collection.objects.link(obj)
        settings = s.scene.pose_from_video_retarget
        settings.source, settings.target = s.result(), obj
        return op, {}

    return setup


def _hips_only(s):
    """A rig of one bone named Hips as the target: the bone map is filled, then refused."""
    import bpy

    data = bpy.data.armatures.new("HipsOnly")
    obj = bpy.data.objects.new("HipsOnly", data)
    s.scene.collection.objects.link(obj)
    source = s.result()
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    bone = data.edit_bones.new("Hips")
    bone.head, bone.tail = (0.0, 0.0, 1.0), (0.0, 0.0, 1.2)
    bpy.ops.object.mode_set(mode="OBJECT")
    settings = s.scene.pose_from_video_retarget
    settings.source, settings.target = source, obj
    return "retarget", {}


def _place(location):
    def setup(s):
        s.photo()
        return "image_place_joint", {"location": location}

    return setup


def _coincident_photo(s):
    import bpy

    s.photo()
    for _ in range(14):
        assert bpy.ops.pose_from_video.image_place_joint(location=(0.4, 0.6)) == {"FINISHED"}
    return "pose_from_image", {}


def _rig_without_hips_photo(s):
    import bpy

    from tests.blender.test_image import _truth_clicks

    clip = s.photo()
    clicks, _ = _truth_clicks(0, 30.0, 10.0, tuple(clip.size))
    for co in clicks:
        assert bpy.ops.pose_from_video.image_place_joint(location=tuple(co)) == {"FINISHED"}
    bpy.context.view_layer.objects.active = user_rig()
    return "pose_from_image", {}


def _hostile_alternative(s):
    from pose_from_video.image import bridge as image_bridge

    photo = s.photo()
    entry = {"clip": photo.name, "alternative_keyed": False, "camera": [0.0] * 5}
    for part in ("keyed", "offered"):
        entry[f"{part}_rotations"], entry[f"{part}_positions"] = [1.0, 2.0], [0.0]
    s.result()[image_bridge.ALTERNATIVE_PROP] = {"1": entry}
    return "use_mirrored_alternative", {}


def _resolve_coincident(s):
    from pose_from_video.video import result_link

    result_link.link_result(s.result(), s.clip)
    s.coincident_markers()
    return "resolve", {"preset": "ch4"}


def _around_frame(change):
    """Re-solve Around Frame on a result linked to the clip, after ``change(s)``."""

    def setup(s):
        from pose_from_video.video import result_link

        result_link.link_result(s.result(), s.clip)
        change(s)
        return "resolve_around_frame", {}

    return setup


def _known_pose_of(rig_maker, text=None):
    def setup(s):
        import bpy

        rig = rig_maker()
        bpy.context.view_layer.objects.active = rig
        if text is not None:
            s.clip["pose_from_video_known_3d"] = text
        return "mark_known_pose", {}

    return setup


def _preset_name(name):
    def setup(s):
        import bpy

        rig = _mixamo()
        s.scene.pose_from_video_retarget.target = rig
        assert bpy.ops.pose_from_video.retarget_detect() == {"FINISHED"}
        return "retarget_save_preset", {"name": name}

    return setup


def _set(prop, value):
    def change(obj, armature):
        if prop == "frame_step":
            obj[armature.RESULT_KEY]["frame_step"] = value
        else:
            obj[armature.ARRAYS_KEY][prop] = value

    return change


def _nan_positions(obj, armature):
    stored = obj[armature.ARRAYS_KEY]
    stored["positions"] = [float("nan")] * len(stored["positions"])


CASES = {
    # import tracks: the file
    "import_tracks: a folder": (  # a folder is an OpenPose sequence: this one has none
        _import(lambda s: str(s.folder)),
        r"expected OpenPose \*_keypoints\.json files, got none",
    ),
    "import_tracks: missing": (
        _import(lambda s: str(s.folder / "no.json")),
        r"no\.json: expected an existing keypoint file, got none",
    ),
    "import_tracks: a broken link": (
        _import(
            lambda s: os.symlink(s.folder / "gone", s.folder / "l.json") or str(s.folder / "l.json")
        ),
        r"got a broken symbolic link",
    ),
    "import_tracks: cut short": (
        _import(lambda s: s.write("cut.json", json.dumps(s.tracks_dict())[:200])),
        r"cut\.json: expected JSON, got a syntax error",
    ),
    "import_tracks: not UTF-8": (
        _import(
            lambda s: (
                (s.folder / "b.json").write_bytes(b'{"fps": \xff}') and str(s.folder / "b.json")
            )
        ),
        r"expected UTF-8 JSON text",
    ),
    "import_tracks: nested 70 deep": (
        _hostile_tracks(_deep),
        r"expected JSON nested at most 64 deep",
    ),
    # import tracks: the numbers and the geometry
    "import_tracks: fps NaN": (
        _hostile_tracks(lambda d: d.update(fps=float("nan"))),
        r"hostile\.json: expected a positive fps, got nan|'fps'.*got nan",
    ),
    "import_tracks: fps of 400 digits": (
        _hostile_tracks(lambda d: d.update(fps=10**400)),
        r"expected fps as a finite number in \[1, 1000\].*about 401 digits",
    ),
    "import_tracks: fps 1e6": (
        _hostile_tracks(lambda d: d.update(fps=1e6)),
        r"expected fps as a finite number in \[1, 1000\]",
    ),
    "import_tracks: image_size 2^63": (
        _hostile_tracks(lambda d: d.update(image_size=[2**63, 180])),
        r"hostile\.json: expected .*image_size",
    ),
    "import_tracks: a point at 1e308": (
        _hostile_tracks(lambda d: d["frames"][3][1].__setitem__(0, 1e308)),
        r"hostile\.json: frame 3, point 1: expected finite numbers \(null for missing\) "
        r"within \+-1e\+06 px, got \[1e\+308",
    ),
    "import_tracks: points on one pixel": (
        _hostile_tracks(lambda d: d.update(frames=[[[10.0, 10.0]] * 5] * N_FRAMES)),
        r"frame 0: expected its 5 visible points spanning at least 1 px",
    ),
    "import_tracks: points scaled by 1e-300": (
        _hostile_tracks(
            lambda d: d.update(frames=(np.array(d["frames"], float) * 1e-300).tolist())
        ),
        r"spanning at least 1 px, got them all within 1\.\d+e-298 px",
    ),
    "import_tracks: no frames": (
        _hostile_tracks(lambda d: d.update(frames=[])),
        r"hostile\.json: expected",
    ),
    "import_tracks: a joint named 1": (
        _hostile_tracks(lambda d: d.update(joints=[1, *d["joints"][1:]])),
        r"hostile\.json: expected",
    ),
    # export tracks
    "export_tracks: a folder": (
        lambda s: ("export_tracks", {"filepath": str(s.folder)}),
        r"expected a path for the output file, got a folder",
    ),
    "export_tracks: under a file": (
        lambda s: ("export_tracks", {"filepath": str(s.folder / "a_file" / "t.json")}),
        r"a_file/t\.json: expected a folder .*a_file for the output, got a file",
    ),
    # OpenPose
    "import_openpose: a file": (
        lambda s: ("import_openpose", {"directory": str(s.folder / "a_file")}),
        r"a_file: expected a folder of OpenPose \*_keypoints\.json files",
    ),
    "import_openpose: an empty folder": (
        _openpose(lambda f: None),
        r"expected OpenPose \*_keypoints\.json files, got none",
    ),
    "import_openpose: NaN keypoints": (
        _openpose(_nan_keypoints),
        r"c_000000000000_keypoints\.json: person 0: expected finite keypoint values",
    ),
    "import_openpose: cut short": (
        _openpose(
            lambda f: (f / "c_000000000000_keypoints.json").write_text(
                '{"people": [{"pose_keypoints_2d": [1,'
            )
        ),
        r"c_000000000000_keypoints\.json: expected OpenPose JSON, got unreadable text",
    ),
    # markers and tracking
    "add_markers: pattern larger than the search area": (
        lambda s: (
            s.scene.pose_from_video.__setattr__("pattern_size", 61),
            s.scene.pose_from_video.__setattr__("search_size", 31),
            ("add_markers", {}),
        )[-1],
        r"expected a search size larger than the pattern size 61, got 31",
    ),
    "track: the clip's file moved away (was a segfault)": (
        lambda s: (
            setattr(s.clip, "filepath", str(s.folder / "moved" / "frame_0001.png")),
            ("track", {"method": "BLENDER"}),
        )[-1],
        r"moved/frame_0001\.png: expected the file of clip 'frame_0001\.png' \(a frame to track\)",
    ),
    "track: the clip's frames deleted (was accepted, markers moved)": (
        _track(missing=[f"frame_{t:04d}.png" for t in range(1, N_FRAMES + 1)]),
        r"frame_0001\.png: expected the file of clip 'frame_0001\.png' \(a frame to track\), "
        r"got none",
    ),
    "track: one frame of the sequence deleted (was accepted, markers moved)": (
        _track(missing=["frame_0012.png"]),
        r"frame_0012\.png: expected the file of clip",
    ),
    "track: outside the clip": (
        _track(frame=500),
        r"Frame 500 is outside the clip: expected a scene frame of 'frame_0001\.png' \(1-30\), "
        r"got 500",
    ),
    "track_prior: a frame deleted": (
        _track(missing=["frame_0012.png"], method="PRIOR"),
        r"frame_0012\.png: expected the file of clip",
    ),
    "track_prior: on the last frame": (
        _track(frame=N_FRAMES, method="PRIOR"),
        r"expected a start frame inside the clip before its last frame",
    ),
    "mark_keyframe: outside the clip": (
        lambda s: (s.scene.__setattr__("frame_current", 500), ("mark_keyframe", {}))[-1],
        r"Frame 500 is outside the clip",
    ),
    "mark_known_pose: a rig without hips": (
        _known_pose_of(user_rig),
        r"expected a hips or pelvis bone to carry the root motion, got bones \['root'\]",
    ),
    "mark_known_pose: the property's points a number (was a traceback)": (
        _known_pose_of(user_rig, '{"frames": [0], "points": 5}'),
        r"property 'pose_from_video_known_3d' points of shape \(1, 19, 3\), got \(\)",
    ),
    "mark_known_pose: the property's points at 1e300": (
        _known_pose_of(user_rig, json.dumps({"frames": [0], "points": [[[1e300, 0, 0]] * 19]})),
        r"property 'pose_from_video_known_3d' points \(metres\) finite and within \+-10000",
    ),
    "next_residual_frame: no result": (
        lambda s: ("next_residual_frame", {}),
        r"Reconstruct first: expected a result armature of clip 'frame_0001\.png'",
    ),
    # the knowledge base
    "build_kb: a library of broken files only": (
        _library(_broken_files),
        r"expected at least one MoCap clip for the knowledge base, got none",
    ),
    "build_kb: the library folder missing": (
        lambda s: (_prefs().__setattr__("mocap_dirs", str(s.folder / "nolib")), ("build_kb", {}))[
            -1
        ],
        r"expected a MoCap file or folder, got missing path .*nolib",
    ),
    "build_kb: the cache a file (was a traceback in poll)": (
        lambda s: (
            _prefs().__setattr__("kb_cache_dir", str(s.folder / "a_file")),
            ("build_kb", {}),
        )[-1],
        r"a_file: expected a path for the knowledge-base cache folder, got a file",
    ),
    "reconstruct: the cache a file (was a traceback in poll)": (
        lambda s: (
            _prefs().__setattr__("kb_cache_dir", str(s.folder / "a_file")),
            ("reconstruct", {}),
        )[-1],
        r"a_file: expected a path for the knowledge-base cache folder, got a file",
    ),
    "reconstruct: the scene's saved knowledge base's meta.json a list (was a traceback)": (
        _saved_meta("[1, 2]"),
        r"saved_kb/meta\.json: expected a JSON object, got list",
    ),
    # reconstruct
    "reconstruct: markers on one pixel": (
        lambda s: (s.coincident_markers(), ("reconstruct", {}))[-1],
        r"frame 0: expected its 5 visible points spanning at least 1 px, got them all within 0 px",
    ),
    "reconstruct: every marker disabled": (
        lambda s: (
            [setattr(m, "mute", True) for t in s.clip.tracking.tracks for m in t.markers],
            ("reconstruct", {}),
        )[-1],
        r"expected tracks with at least one visible point, got all null",
    ),
    "reconstruct: a one-frame clip": (
        lambda s: (
            s.scene.__setattr__(
                "active_clip", movie_clip(s.folder / "one", synthetic_tracks(n_frames=1))
            ),
            ("reconstruct", {}),
        )[-1],
        r"expected at least 2 frames for a video solve, got 1",
    ),
    "reconstruct: known poses of one joint": (
        _with_known_property(json.dumps({"frames": [0], "points": [[[0.0, 0.0, 1.0]]]})),
        r"property 'pose_from_video_known_3d' points of shape \(1, 19, 3\), got \(1, 1, 3\)",
    ),
    "reconstruct: known poses not JSON": (
        _with_known_property("nope"),
        r"expected clip 'frame_0001\.png' property 'pose_from_video_known_3d' as JSON",
    ),
    "reconstruct: known frame 2^70": (
        _with_known_property(json.dumps({"frames": [2**70], "points": [[[0.0, 0.0, 1.0]] * 19]})),
        r"property 'pose_from_video_known_3d' frames as an integer in \[0, 1000000\]",
    ),
    # exports
    "export_bvh: a folder": (
        _export("bvh", "folder"),
        r"expected a path for the BVH file, got a folder",
    ),
    "export_bvh: under a file": (
        _export("bvh", "under a file"),
        r"a_file/r\.bvh: expected a folder .*a_file for the BVH, got a file",
    ),
    "export_bvh: no such folder": (
        _export("bvh", "no folder"),
        r"missing/r\.bvh: expected an existing folder",
    ),
    "export_fbx: a folder (was a traceback)": (
        _export("fbx", "folder"),
        r"expected a path for the FBX file, got a folder",
    ),
    "export_fbx: under a file (was a traceback)": (
        _export("fbx", "under a file"),
        r"a_file/r\.fbx: expected a folder .*a_file for the FBX, got a file",
    ),
    "export_fbx: a name too long (was a traceback)": (
        _export("fbx", "too long"),
        r"expected a path for the FBX file, got File name too long",
    ),
    "export_bvh: stored arrays cut (was a traceback)": (
        _stored_result("bvh", _set("positions", [1.0, 2.0])),
        r"property 'pose_from_video_result' 'positions' as numbers of its shape",
    ),
    "export_bvh: stored rotations NaN": (
        _stored_result("bvh", _set("rotations", [float("nan")] * 4)),
        r"property 'pose_from_video_result' 'rotations'",
    ),
    # retarget
    "retarget: stored arrays cut (was a traceback)": (
        _stored_result("retarget", _set("positions", [1.0, 2.0])),
        r"property 'pose_from_video_result' 'positions' as numbers of its shape",
    ),
    "retarget: stored positions NaN": (
        _stored_result("retarget", _nan_positions),
        r"property 'pose_from_video_result' 'positions' finite and within \+-10000",
    ),
    "retarget: a frame step of 0 (was accepted)": (
        _stored_result("retarget", _set("frame_step", 0.0)),
        r"property 'pose_from_video' 'frame_step' as a finite number in \[1e-06, 1e\+06\]",
    ),
    "retarget: a rig of one hips bone (was a bone map left filled)": (
        _hips_only,
        r"expected bones for the canonical joints \['spine', .*\] \(or their neighbours\) in the "
        r"bone map, got a map of \['pelvis'\]",
    ),
    "retarget: a target without bones": (
        _no_bones("retarget"),
        r"expected an armature with bones, got 'Bare' without any",
    ),
    "retarget_detect: a target without bones": (
        _no_bones("retarget_detect"),
        r"expected an armature with bones, got 'Bare' without any",
    ),
    "retarget_save_preset: a name of 300 characters (was a traceback)": (
        _preset_name("a" * 300),
        r"expected a preset name of 1 to 64 letters",
    ),
    "retarget_save_preset: a path": (
        _preset_name("../evil"),
        r"expected a preset name of 1 to 64 letters, digits, '_', '-' or '\.', got '\.\./evil'",
    ),
    "retarget_save_preset: a built-in name": (
        _preset_name("mixamo"),
        r"expected a preset name other than the built-in presets",
    ),
    # image
    "image_place_joint: NaN (was accepted)": (
        _place((float("nan"), 0.5)),
        r"expected the head marker's x \(normalised\) as a finite number in \[-1, 2\], got nan",
    ),
    "image_place_joint: 1e30 (was accepted)": (
        _place((0.5, 1e30)),
        r"expected the head marker's y \(normalised\) as a finite number in \[-1, 2\], "
        r"got 1\.0+\d*e\+30",
    ),
    "pose_from_image: every joint on one pixel": (
        _coincident_photo,
        r"frame 0: expected its 14 visible points spanning at least 1 px, got them all within 0 px",
    ),
    "pose_from_image: onto a rig without hips": (
        _rig_without_hips_photo,
        r"expected a hips or pelvis bone",
    ),
    "detect_joints: a uniform grey photo": (
        lambda s: (s.photo(), ("detect_joints", {}))[-1],
        r"no person found in the image: the image is uniform",
    ),
    "detect_joints: the photo no longer an image": (
        lambda s: (
            s.photo(),
            (s.folder / "photo" / "frame_0001.png").write_bytes(b"not a PNG any more"),
            ("detect_joints", {}),
        )[-1],
        r"expected an image OpenCV can read",
    ),
    "image_click_joints: not in the Clip Editor": (
        lambda s: (s.photo(), ("image_click_joints", {}))[-1],
        r"Start it from the Clip Editor showing the image",
    ),
    "use_mirrored_alternative: a stored reading cut": (
        _hostile_alternative,
        r"expected property 'pose_from_video_image_alternatives' to hold the offered "
        r"reading \(19 joints\)",
    ),
    "resolve: markers on one pixel": (
        _resolve_coincident,
        r"frame 0: expected its 5 visible points spanning at least 1 px",
    ),
    "resolve_around_frame: no result armature linked to the clip": (
        lambda s: (s.result(), ("resolve_around_frame", {}))[-1],
        r"Reconstruct Motion first: the clip has no result armature",
    ),
    "resolve_around_frame: the current frame after the clip": (
        _around_frame(lambda s: s.scene.frame_set(N_FRAMES + 5)),
        rf"expected the current frame within clip 'frame_0001.png'\'s frames 1-{N_FRAMES}, "
        rf"got {N_FRAMES + 5}",
    ),
    "resolve_around_frame: the current frame before the clip": (
        _around_frame(lambda s: s.scene.frame_set(-3)),
        r"expected the current frame within clip .* got -3",
    ),
    "resolve_around_frame: no knowledge base (no MoCap library)": (
        _around_frame(lambda s: setattr(_prefs(), "mocap_dirs", "")),
        r"poll\(\) expected a MoCap library folder in the add-on.s preferences, got none",
    ),
    "resolve_around_frame: markers on one pixel": (
        _around_frame(lambda s: s.coincident_markers()),
        r"frame 0: expected its 5 visible points spanning at least 1 px",
    ),
    "resolve_around_frame: the stored result cut short": (
        _around_frame(lambda s: _cut_stored(s)),
        r"expected object 'Result' property 'pose_from_video_result' 'rotations' of shape "
        r"\(2, 19, 4\), got \(30, 19, 4\)",
    ),
}


def _cut_stored(s) -> None:
    import bpy

    from pose_from_video import armature

    obj = bpy.context.view_layer.objects.active
    stored = obj[armature.ARRAYS_KEY]
    shapes = stored["shapes"].to_dict()
    shapes["positions"] = [2] + list(shapes["positions"][1:])
    stored["positions"] = list(stored["positions"])[: int(np.prod(shapes["positions"]))]
    stored["shapes"] = shapes


# The scene settings a case may change: put back after each.
_PREFS = ("mocap_dirs", "kb_cache_dir")


@pytest.fixture
def hostile(tmp_path, empty_scene):
    from pose_from_video.video import kb

    fast_settings(empty_scene)
    saved = {k: getattr(_prefs(), k) for k in _PREFS}
    yield Scene(tmp_path, empty_scene)
    for k, v in saved.items():
        setattr(_prefs(), k, v)
    kb.forget()


def _run(op: str, kwargs: dict) -> None:
    """The operator as the UI runs it: EXEC_DEFAULT with an undo push."""
    getattr(_ops(), op)("EXEC_DEFAULT", True, **kwargs)


@pytest.mark.parametrize("name", list(CASES))
def test_a_hostile_input_gives_one_report_and_changes_nothing(hostile, name):
    setup, match = CASES[name]
    op, kwargs = setup(hostile)
    assert op == name.split(":")[0]
    before = scene_state()
    with pytest.raises(RuntimeError, match=match) as error:
        _run(op, kwargs)
    report = str(error.value).strip()
    assert len(report.splitlines()) == 1 and "Traceback" not in report, report
    assert "expected" in report or "poll()" in report, report  # a poll's message: a UI hint
    assert differences(before, scene_state()) == []

    def again():
        with pytest.raises(RuntimeError, match=match):
            _run(op, kwargs)

    assert undo_steps_of(again) == 0


def test_a_corrupt_cache_is_rebuilt(hostile):
    """The preferences' cached knowledge base with its meta.json a list (a traceback once):
    core refuses the cache as corrupt, so it is rebuilt from the library and Reconstruct goes
    on; the cache holds a knowledge base again."""
    import bpy

    from pose_from_video.video import kb

    op, kwargs = _cache_meta("[1, 2]")(hostile)
    assert getattr(_ops(), op)(**kwargs) == {"FINISHED"}
    _, folder, _ = kb.kb_location(bpy.context, F5)
    meta = json.loads((folder / "meta.json").read_text())
    assert isinstance(meta, dict) and meta["clips"] and meta["inputs_digest"], meta


SUCCEEDING = {
    "mark_keyframe": (lambda s: ("mark_keyframe", {}), 1),
    "import_tracks": (
        lambda s: ("import_tracks", {"filepath": s.write("t.json", s.tracks_dict())}),
        1,
    ),
    "export_tracks": (lambda s: ("export_tracks", {"filepath": str(s.folder / "out.json")}), 0),
    "reconstruct": (lambda s: ("reconstruct", {}), 1),
    "export_bvh": (
        lambda s: (s.result(), ("export_bvh", {"filepath": str(s.folder / "r.bvh")}))[-1],
        0,
    ),
}


@pytest.mark.parametrize("name", list(SUCCEEDING))
def test_one_undo_step_each(hostile, name):
    """The undo measurement itself: an operator that changes the scene leaves one step, one
    that writes a file only (bl_options without UNDO) leaves none."""
    setup, steps = SUCCEEDING[name]
    op, kwargs = setup(hostile)
    assert undo_steps_of(lambda: _run(op, kwargs)) == steps


def test_every_operator_has_a_hostile_case():
    """Each operator of the add-on is among the cases (named ``operator: what is wrong``)."""
    import pose_from_video

    operators = {
        cls.bl_idname.split(".")[1]
        for module in pose_from_video._MODULES
        for cls in module.CLASSES
        if getattr(cls, "bl_idname", "").startswith("pose_from_video.")
    }
    assert operators - {name.split(":")[0] for name in CASES} == {"image_skip_joint"}


def test_nothing_to_skip_is_a_warning_and_changes_nothing(hostile, capfd):
    """Skip Joint when every joint is placed or skipped: no error, a warning (reports of
    warnings do not raise), CANCELLED, no undo step."""
    import bpy

    hostile.photo()
    for _ in range(14):
        assert bpy.ops.pose_from_video.image_skip_joint() == {"FINISHED"}
    before = scene_state()
    capfd.readouterr()
    assert bpy.ops.pose_from_video.image_skip_joint("EXEC_DEFAULT", True) == {"CANCELLED"}
    assert "Every joint is placed or skipped at this frame" in "".join(capfd.readouterr())
    assert differences(before, scene_state()) == []
    assert (
        undo_steps_of(lambda: bpy.ops.pose_from_video.image_skip_joint("EXEC_DEFAULT", True)) == 0
    )
