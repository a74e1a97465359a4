"""Hostile knowledge-base folders (issue 16): each damage of a real saved knowledge base gives
one line naming the file and the field, expected vs got, from ``load_knowledge_base`` and from
every command that takes ``--kb``; nothing crashes.

The knowledge base is built once from the real DeepMimic walk (39 poses, F5 and F14, 90 x 45
degree cameras) and copied for each case.
"""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from core.cli import main
from core.errors import InputError
from core.ingest.mocap import load_library
from core.knowledge.knowledge_base import (
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
    save_knowledge_base,
)
from core.knowledge.retrieval import cached_retriever

from .hostile_data import WALK, needs_data, tracks_dict

pytestmark = needs_data


@pytest.fixture(scope="module")
def saved_kb(tmp_path_factory) -> Path:
    clips, _ = load_library([WALK])
    kb = build_knowledge_base(clips, KBSettings(az_step=90, el_step=45, features=("F5", "F14")))
    folder = tmp_path_factory.mktemp("kb") / "kb"
    save_knowledge_base(kb, folder, "digest")
    return folder


@pytest.fixture
def kb(saved_kb, tmp_path) -> Path:
    """A copy of the saved knowledge base to damage."""
    return Path(shutil.copytree(saved_kb, tmp_path / "kb"))


def _meta(folder: Path, change) -> None:
    meta = json.loads((folder / "meta.json").read_text())
    change(meta)
    (folder / "meta.json").write_text(json.dumps(meta))  # NaN and Infinity written as such


def _npy(folder: Path, name: str, make) -> None:
    a = np.load(folder / f"{name}.npy")
    np.save(folder / f"{name}.npy", make(a), allow_pickle=True)


def _cut(folder: Path, name: str, keep: float) -> None:
    data = (folder / f"{name}.npy").read_bytes()
    (folder / f"{name}.npy").write_bytes(data[: int(len(data) * keep)])


def _pose(a: np.ndarray, i: int) -> np.ndarray:
    """(N, 1, 1) True at pose i of an array of poses (N, J, d)."""
    return (np.arange(len(a)) == i)[:, None, None]


def _nested(depth: int):
    value: list = []
    for _ in range(depth):
        value = [value]
    return value


def _set(*path_and_value):
    *path, value = path_and_value

    def change(meta):
        node = meta
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return change


DAMAGES = {
    "meta.json not JSON": (
        lambda f: (f / "meta.json").write_text('{"format": '),
        r"meta.json: expected JSON, got a syntax error at line 1",
    ),
    "meta.json not UTF-8": (
        lambda f: (f / "meta.json").write_bytes(b'{"format": "\xff"}'),
        r"meta.json: expected UTF-8 JSON text",
    ),
    "meta.json a list": (
        lambda f: (f / "meta.json").write_text("[1, 2]"),
        r"meta.json: expected a JSON object, got list",
    ),
    "meta.json nested 100 deep": (
        lambda f: _meta(f, _set("clips", 0, "label", _nested(100))),
        r"meta.json: expected JSON nested at most 64 deep",
    ),
    "meta.json a folder": (
        lambda f: ((f / "meta.json").unlink(), (f / "meta.json").mkdir()),
        r"meta.json: expected an existing knowledge-base meta.json file, got a folder",
    ),
    "a 401-digit n_frames": (
        lambda f: _meta(f, _set("clips", 0, "n_frames", 10**400)),
        r"meta.json: 'clips'\[0\] 'n_frames' as an integer in \[1, 1000000\], got an integer of "
        r"about 401 digits",
    ),
    "n_frames 10 more than the arrays": (
        lambda f: _meta(f, lambda m: m["clips"][0].update(n_frames=m["clips"][0]["n_frames"] + 10)),
        r"positions.npy: expected an array of shape \(49, 19, 3\), got \(39, 19, 3\)",
    ),
    "a float first_pose": (
        lambda f: _meta(f, _set("clips", 0, "first_pose", 0.0)),
        r"'clips'\[0\] 'first_pose' as an integer in \[0, 0\], got 0.0",
    ),
    "joint_names a string": (
        lambda f: _meta(f, _set("joint_names", "pelvis")),
        r"meta.json: 'joint_names': expected a list of 1 to 10000 names, got 'pelvis'",
    ),
    "a joint name that is a number": (
        lambda f: _meta(f, _set("joint_names", 3, 7)),
        r"'joint_names': expected names as strings, got 7",
    ),
    "a parent after its child": (
        lambda f: _meta(f, _set("parents", 1, 5)),
        r"'parents'\[1\] as an integer in \[0, 0\], got 5",
    ),
    "NaN fps": (
        lambda f: _meta(f, _set("settings", "fps", math.nan)),
        r"'settings' 'fps' as a finite number in \[1, 1000\] frames per second, got nan",
    ),
    "infinite az_step": (
        lambda f: _meta(f, _set("settings", "az_step", math.inf)),
        r"'settings' 'az_step' as a finite number in \[0.001, 360\] degrees, got inf",
    ),
    "an unknown setting": (
        lambda f: _meta(f, _set("settings", "speed", 2)),
        r"'settings': expected keys among \[.*\], got \['speed'\]",
    ),
    "mirror as text": (
        lambda f: _meta(f, _set("settings", "mirror", "yes")),
        r"'settings' 'mirror': expected true or false, got 'yes'",
    ),
    "an unknown normalisation": (
        lambda f: _meta(f, _set("normalisation", "loud")),
        r"'normalisation': expected one of \['rms', 'height', 'centre'\], got 'loud'",
    ),
    "a feature set whose file is missing": (
        lambda f: _meta(f, _set("feature_joints", "F7", ["head", "neck"])),
        r"features_F7.npy: expected an existing knowledge-base array file, got none",
    ),
    "a feature-set name that climbs out": (
        lambda f: _meta(f, _set("feature_joints", "../../x", ["head"])),
        r"expected feature-set names of letters, digits, .*, got '../../x'",
    ),
    "a feature joint not in joint_names": (
        lambda f: _meta(f, _set("feature_joints", "F5", ["head", "tail"])),
        r"'feature_joints'\['F5'\]: expected joints of 'joint_names', got \['tail'\]",
    ),
    "an array file missing": (
        lambda f: (f / "rotations.npy").unlink(),
        r"rotations.npy: expected an existing knowledge-base array file, got none",
    ),
    "an array file that is a folder": (
        lambda f: ((f / "cameras.npy").unlink(), (f / "cameras.npy").mkdir()),
        r"cameras.npy: expected an existing knowledge-base array file, got a folder",
    ),
    "a truncated .npy": (
        lambda f: _cut(f, "positions", 0.5),
        r"positions.npy: expected \d+ bytes for an array of shape \(39, 19, 3\) float32, got "
        r"\d+ \(the file is cut short\)",
    ),
    "a .npy cut inside its header": (
        lambda f: _cut(f, "features_F5", 0.0001),
        r"features_F5.npy: expected a .npy array file, got an unreadable header",
    ),
    "features of the wrong width": (
        lambda f: _npy(f, "features_F14", lambda a: a[:, :10]),
        r"features_F14.npy: expected an array of shape \(468, 28\), got \(468, 10\)",
    ),
    "an object array (a pickle)": (
        lambda f: _npy(f, "offsets", lambda a: a.astype(object)),
        r"offsets.npy: expected an array of numbers, got dtype object",
    ),
    "float clip numbers": (
        lambda f: _npy(f, "clip_of_pose", lambda a: a.astype(np.float64)),
        r"clip_of_pose.npy: expected integers, got dtype float64",
    ),
    "a pose in the wrong clip": (
        lambda f: _npy(f, "clip_of_pose", lambda a: np.where(np.arange(len(a)) == 5, 3, a)),
        r"clip_of_pose.npy: expected 0 at pose 5 \(the poses of meta.json's clips in order\), "
        r"got 3",
    ),
    "a NaN camera": (
        lambda f: _npy(f, "cameras", lambda a: np.where(a == a[1, 0], np.nan, a)),
        r"cameras.npy azimuths finite and within \+-360 degrees, got nan at index \[1\]",
    ),
    "a NaN joint position": (
        lambda f: _npy(f, "positions", lambda a: np.where(_pose(a, 1), np.nan, a)),
        r"positions.npy \(pose 0 on\) finite and within \+-10 m, got nan at index \[1, 0, 0\]",
    ),
    "a quaternion of length 0.5": (
        lambda f: _npy(f, "rotations", lambda a: np.where(_pose(a, 7), 0.5 * a, a)),
        r"rotations.npy: expected unit quaternions, got one of length 0.5 at pose 7",
    ),
    "an offset of 1e20 m": (
        lambda f: _npy(f, "offsets", lambda a: a * 1e20),
        r"offsets.npy finite and within \+-10000 m, got",
    ),
}


@pytest.mark.parametrize("name", list(DAMAGES))
def test_a_damaged_knowledge_base_gives_one_line_naming_the_file(kb, name, capsys):
    damage, match = DAMAGES[name]
    damage(kb)
    with pytest.raises(InputError, match=match) as e:
        load_knowledge_base(kb)
    assert "\n" not in str(e.value) and str(kb) in str(e.value)
    assert main(["kb", "info", str(kb)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and err.startswith("error: ")


def test_a_kb_path_that_is_a_file_missing_or_a_broken_link(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "link").symlink_to(tmp_path / "gone")
    for name, got in (("file", "a file"), ("none", "none"), ("link", "a broken symbolic link")):
        with pytest.raises(
            InputError, match=f"expected an existing knowledge-base folder, got {got}"
        ):
            load_knowledge_base(tmp_path / name)


def test_every_kb_command_gives_the_one_line(kb, tmp_path, capsys):
    DAMAGES["a truncated .npy"][0](kb)
    tracks = tmp_path / "t.json"
    tracks.write_text(json.dumps(tracks_dict(12, known=False)))
    runs = [
        [
            "solve",
            "video",
            "--kb",
            str(kb),
            "--tracks",
            str(tracks),
            "--out",
            str(tmp_path / "r.npz"),
        ],
        [
            "solve",
            "image",
            "--kb",
            str(kb),
            "--joints",
            str(tracks),
            "--out",
            str(tmp_path / "i.npz"),
        ],
        [
            "evaluate",
            "video",
            "--kb",
            str(kb),
            "--clips",
            str(WALK),
            "--json",
            str(tmp_path / "e.json"),
        ],
        ["evaluate", "retrieval", "--kb", str(kb), "--clips", str(WALK)],
        ["kb", "info", str(kb)],
    ]
    for argv in runs:
        assert main(argv) == 2, argv
        out, err = capsys.readouterr()
        assert err.count("\n") == 1 and "positions.npy: expected" in err and "cut short" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kb", "t.json"]  # nothing written


def test_a_dangling_link_in_the_folder_and_a_corrupt_saved_tree(kb):
    (kb / "stray").symlink_to(kb / "gone")  # bytes_on_disk stat-ed it: now it is not followed
    loaded = load_knowledge_base(kb)
    assert loaded.n_poses == 39 and loaded.meta["bytes_on_disk"] > 0
    r = cached_retriever(loaded, kb, "F5")  # builds and saves the tree
    (tree,) = kb.glob("tree_F5_*.pkl")
    tree.write_bytes(b"\x80\x05garbage")  # a pickle that fails in some odd way
    again = cached_retriever(load_knowledge_base(kb), kb, "F5")  # rebuilt, not a crash
    assert again.n_rows == r.n_rows == 39 * loaded.n_cameras
    assert tree.stat().st_size > 1000


class _RunsCode:
    """A pickle that would run a shell command when unpickled with plain ``pickle.load``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def test_a_saved_tree_that_would_run_code_is_refused_and_rebuilt(kb, tmp_path):
    """A knowledge base from someone else whose tree pickle names os.system: refused by the
    tree's unpickler (nothing runs), then rebuilt by cached_retriever."""
    import pickle

    from core.knowledge.retrieval import Retriever

    loaded = load_knowledge_base(kb)
    cached_retriever(loaded, kb, "F5")
    (tree,) = kb.glob("tree_F5_*.pkl")
    marker = tmp_path / "ran"
    tree.write_bytes(pickle.dumps({"format": _RunsCode(marker)}))
    with pytest.raises(
        InputError, match=r"expected a saved kd-tree .*got a reference to \w+\.system"
    ):
        Retriever.load_tree(loaded, tree, "F5")
    again = cached_retriever(load_knowledge_base(kb), kb, "F5")
    assert not marker.exists()
    assert again.n_rows == 39 * loaded.n_cameras and tree.stat().st_size > 1000


def test_non_finite_features_are_refused_when_the_tree_is_built(kb):
    _npy(kb, "features_F5", lambda a: np.where(np.arange(len(a))[:, None] == 9, np.inf, a))
    loaded = load_knowledge_base(kb)  # the features are mapped, not read, at load
    with pytest.raises(InputError, match=r"features_F5.npy: expected finite features within "):
        cached_retriever(loaded, kb, "F5")
