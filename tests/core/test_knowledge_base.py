"""Knowledge base: normalised poses, 2D features, mirroring, the on-disk cache."""

import json
import os
import shutil
import time
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from core.body import quaternion as quat
from core.body.canonical import MIRROR_INDEX, canonical_clip_from_positions
from core.body.projection import normalize_2d, project
from core.errors import InputError
from core.ingest.mocap import load_clip
from core.knowledge.knowledge_base import (
    FORMAT,
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
    load_or_build,
    save_knowledge_base,
)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared MoCap data not found at {DATA}")
CLIPS = (
    "cmu_bvh/daz/02_01.bvh",
    "human_other/bandai_namco_1/dataset-1_walk_normal_001.bvh",
    "deepmimic/humanoid3d_walk.txt",
    "cmu_deepmimic/02_01.txt",
)
SMALL = KBSettings(az_step=30.0, el_step=30.0, features=("F5", "F14"))
N_CAMERAS = 12 * 4  # azimuth 0-30-330, elevation 0-30-90


@cache
def _clips() -> tuple:
    return tuple(load_clip(DATA / rel) for rel in CLIPS)


@cache
def _kb(mirror: bool = False):
    return build_knowledge_base(list(_clips()), replace(SMALL, mirror=mirror))


def _turned(clip, degrees: float, shift) -> object:
    """The clip with its input positions yawed about Z and shifted, re-solved."""
    a = np.radians(degrees)
    rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    p = clip.positions @ rz.T + np.asarray(shift)
    return canonical_clip_from_positions(p, clip.fps, clip.name, clip.meta)


@needs_data
def test_sizes_and_shapes():
    kb = _kb()
    n = sum(c.n_frames for c in _clips())
    assert n == 85 + 195 + 39 + 85  # daz 02_01: (344 - 6 skipped - 1) // 4 + 1
    assert (kb.n_poses, kb.n_cameras) == (n, N_CAMERAS)
    assert kb.positions.shape == (n, 19, 3) and kb.positions.dtype == np.float32
    assert kb.rotations.shape == (n, 19, 4) and kb.rotations.dtype == np.float32
    assert kb.features["F5"].shape == (n * N_CAMERAS, 10)
    assert kb.features["F14"].shape == (n * N_CAMERAS, 28)
    assert kb.features["F5"].dtype == np.float32
    assert kb.info()["n_rows"] == n * N_CAMERAS
    assert kb.clip_of_pose.dtype == np.int32
    for i, (row, clip) in enumerate(zip(kb.clips, _clips(), strict=True)):
        rows = kb.pose_rows(i)
        assert row["n_frames"] == clip.n_frames and row["mirrored"] is False
        np.testing.assert_array_equal(kb.clip_of_pose[rows], i)
        np.testing.assert_array_equal(kb.frame_of_pose[rows], np.arange(clip.n_frames))
    assert [r["clip_id"] for r in kb.clips] == [
        "cmu_02_01",
        "dataset-1_walk_normal_001",
        "humanoid3d_walk",
        "cmu_02_01",
    ]
    # the average skeleton is left/right symmetric
    np.testing.assert_allclose(kb.offsets[MIRROR_INDEX] * [-1, 1, 1], kb.offsets, atol=1e-12)


@needs_data
def test_poses_are_root_centred_without_heading():
    kb = _kb()
    np.testing.assert_array_equal(kb.positions[:, 0], 0.0)
    yaw = quat.yaw_about_z(kb.rotations[:, 0].astype(np.float64))
    assert np.abs(np.angle(np.exp(1j * yaw))).max() < 1e-5
    # and the clips did turn: their raw root headings span a wide range
    raw = np.concatenate([quat.yaw_about_z(c.local_rotations()[:, 0]) for c in _clips()])
    assert np.ptp(np.angle(np.exp(1j * raw))) > 1.0


@needs_data
def test_translating_and_turning_a_clip_changes_nothing():
    clip = _clips()[0]
    a = build_knowledge_base([clip], SMALL)
    b = build_knowledge_base([_turned(clip, 37.0, (3.0, -2.0, 0.0))], SMALL)
    assert np.abs(a.positions - b.positions).max() < 1e-4
    for name in SMALL.features:
        assert np.abs(a.features[name] - b.features[name]).max() < 1e-4


@needs_data
def test_the_headings_removed_are_kept_and_mirrored_ones_turn_the_other_way(tmp_path: Path):
    clip = _clips()[0]
    kb = build_knowledge_base([clip], replace(SMALL, mirror=True))
    n = clip.n_frames
    raw = quat.yaw_about_z(clip.local_rotations()[:, 0])
    assert kb.headings.shape == (2 * n,) and kb.headings.dtype == np.float32
    assert np.abs(kb.headings).max() <= np.pi + 1e-6
    np.testing.assert_allclose(np.exp(1j * kb.headings[:n]), np.exp(1j * raw), atol=1e-5)
    np.testing.assert_allclose(np.exp(1j * kb.headings[n:]), np.exp(-1j * raw), atol=1e-5)
    # turning the clip's input by 37 degrees turns every kept heading by 37 degrees
    turned = build_knowledge_base([_turned(clip, 37.0, (0.0, 0.0, 0.0))], SMALL)
    step = np.angle(np.exp(1j * (turned.headings - kb.headings[:n])))
    np.testing.assert_allclose(step, np.radians(37.0), atol=1e-4)
    save_knowledge_base(kb, tmp_path / "kb")
    np.testing.assert_array_equal(load_knowledge_base(tmp_path / "kb").headings, kb.headings)
    # a knowledge base saved before headings were kept loads without them; as a cache it is
    # built again once, with them
    files = [DATA / CLIPS[0]]
    cached, built, _ = load_or_build(files, tmp_path / "cache", SMALL)
    assert built and cached.headings is not None
    (tmp_path / "cache" / "headings.npy").unlink()
    assert load_knowledge_base(tmp_path / "cache").headings is None
    again, built, _ = load_or_build(files, tmp_path / "cache", SMALL)
    assert built and again.headings is not None
    assert not load_or_build(files, tmp_path / "cache", SMALL)[1]


@needs_data
def test_hostile_headings_are_named(tmp_path: Path):
    kb = build_knowledge_base([_clips()[2]], SMALL)
    save_knowledge_base(kb, tmp_path / "kb")
    bad = np.array(kb.headings)
    bad[3] = np.nan
    np.save(tmp_path / "kb" / "headings.npy", bad)
    with pytest.raises(
        InputError, match=r"headings\.npy finite and within \+-3\.14.* at index \[3\]"
    ):
        load_knowledge_base(tmp_path / "kb")
    np.save(tmp_path / "kb" / "headings.npy", bad[:-1])
    with pytest.raises(
        InputError, match=r"headings\.npy: expected an array of shape \(39\), got \(38,\)"
    ):
        load_knowledge_base(tmp_path / "kb")


@needs_data
def test_feature_rows_are_projections_of_kb_poses():
    kb = _kb()
    rng = np.random.default_rng(0)
    for name in ("F5", "F14"):
        idx = kb.joint_indices(kb.feature_joints[name])
        for row in rng.integers(0, kb.n_poses * kb.n_cameras, size=20):
            pose, cam = divmod(int(row), kb.n_cameras)
            pts = project(kb.positions[pose : pose + 1, idx].astype(np.float64), kb.cameras)
            want = normalize_2d(pts[0, cam], kb.normalisation).ravel()
            np.testing.assert_allclose(kb.features[name][row], want, atol=1e-5)


@needs_data
def test_mirroring_doubles_the_poses():
    plain, kb = _kb(), _kb(mirror=True)
    assert kb.n_poses == 2 * plain.n_poses
    assert [r["mirrored"] for r in kb.clips] == [False, True] * len(CLIPS)
    assert kb.clips[1]["name"] == "02_01~mirror"
    assert kb.clips[1]["clip_id"] == "cmu_02_01"
    orig, mirr = kb.pose_rows(0), kb.pose_rows(1)
    expected = kb.positions[orig][:, MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0], np.float32)
    np.testing.assert_allclose(kb.positions[mirr], expected, atol=1e-6)
    np.testing.assert_allclose(kb.positions[orig], plain.positions[plain.pose_rows(0)], atol=1e-6)


@needs_data
def test_save_load_round_trip_is_memory_mapped(tmp_path: Path):
    kb = _kb()
    size = save_knowledge_base(kb, tmp_path / "kb", "abc")
    t0 = time.perf_counter()
    loaded = load_knowledge_base(tmp_path / "kb")
    seconds = time.perf_counter() - t0
    print(f"knowledge base load: {1e3 * seconds:.1f} ms for {size / 1e6:.1f} MB")
    assert seconds < 2.0
    assert isinstance(loaded.positions, np.memmap)
    assert isinstance(loaded.features["F5"], np.memmap)
    for name in ("offsets", "positions", "rotations", "clip_of_pose", "frame_of_pose", "cameras"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(kb, name))
    for name in kb.features:
        np.testing.assert_array_equal(loaded.features[name], kb.features[name])
    assert loaded.clips == kb.clips
    assert loaded.settings == kb.settings
    assert loaded.feature_joints == kb.feature_joints
    assert loaded.meta["inputs_digest"] == "abc"
    assert loaded.info()["bytes_on_disk"] == size
    assert not isinstance(load_knowledge_base(tmp_path / "kb", mmap=False).positions, np.memmap)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kb"]  # no temp folder left behind
    # re-saving a loaded knowledge base records the new digest, not the one it carries
    save_knowledge_base(loaded, tmp_path / "kb2", "def")
    assert load_knowledge_base(tmp_path / "kb2").meta["inputs_digest"] == "def"


@needs_data
def test_load_or_build_caches_until_inputs_or_settings_change(tmp_path: Path):
    src = tmp_path / "mocap"
    src.mkdir()
    clip = shutil.copy(DATA / CLIPS[2], src)
    (src / "broken.bvh").write_text("HIERARCHY\n")
    folder = tmp_path / "kb"
    kb, built, skipped = load_or_build([src], folder, SMALL)
    assert built and kb.n_poses == 39
    assert [Path(p).name for p, _ in skipped] == ["broken.bvh"]
    kb, built, skipped2 = load_or_build([src], folder, SMALL)
    assert not built and isinstance(kb.positions, np.memmap)
    assert [list(s) for s in skipped] == [list(s) for s in skipped2]
    st = os.stat(clip)
    os.utime(clip, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    assert load_or_build([src], folder, SMALL)[1]
    assert not load_or_build([src], folder, SMALL)[1]
    kb, built, _ = load_or_build([src], folder, replace(SMALL, az_step=90.0))
    assert built and kb.n_cameras == 16


@needs_data
@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda f: (f / "meta.json").write_text("{not json"), "meta.json: expected JSON, got a"),
        (lambda f: (f / "positions.npy").unlink(), "positions.npy: expected an existing kno"),
        (lambda f: (f / "features_F5.npy").write_bytes(b"\x93NUMPY"), "an unreadable header"),
        (
            lambda f: (f / "meta.json").write_text(json.dumps({"format": "other/2"})),
            f"expected format '{FORMAT}', got 'other/2'",
        ),
    ],
    ids=["garbage-meta", "missing-npy", "truncated-npy", "wrong-format"],
)
def test_a_corrupt_cache_raises_and_is_rebuilt(tmp_path: Path, damage, message: str):
    src = [DATA / CLIPS[2]]
    folder = tmp_path / "kb"
    assert load_or_build(src, folder, SMALL)[1]
    damage(folder)
    with pytest.raises(InputError, match=message):
        load_knowledge_base(folder)
    kb, built, _ = load_or_build(src, folder, SMALL)
    assert built and kb.n_poses == 39
    assert not load_or_build(src, folder, SMALL)[1]


def test_a_folder_without_meta_raises(tmp_path: Path):
    with pytest.raises(InputError, match="expected a knowledge-base folder with meta.json"):
        load_knowledge_base(tmp_path)


@needs_data
def test_unknown_feature_set_raises():
    with pytest.raises(InputError, match=r"expected feature sets of \[.*'F5'.*\], got \['F99'\]"):
        build_knowledge_base([_clips()[2]], replace(SMALL, features=("F5", "F99")))


def test_no_clips_raise():
    with pytest.raises(InputError, match="expected at least one MoCap clip for the knowledge base"):
        build_knowledge_base([], SMALL)


def test_bad_settings_raise():
    with pytest.raises(
        InputError, match=r"expected a normalisation of \('rms', 'height', 'centre'"
    ):
        KBSettings(normalisation="max")
    with pytest.raises(InputError, match="expected a positive knowledge-base frame rate, got 0"):
        KBSettings(fps=0)


@needs_data
def test_info_keys_and_values():
    info = _kb().info()
    assert set(info) == {
        "format",
        "n_poses",
        "n_cameras",
        "n_rows",
        "n_clips",
        "poses_by_family",
        "feature_sets",
        "joint_names",
        "normalisation",
        "settings",
        "bytes_in_memory",
        "bytes_on_disk",
    }
    assert info["format"] == FORMAT
    assert (info["n_cameras"], info["n_clips"]) == (N_CAMERAS, 4)
    assert info["feature_sets"]["F5"] == [
        "head",
        "left_wrist",
        "right_wrist",
        "left_ankle",
        "right_ankle",
    ]
    assert info["settings"]["features"] == ["F5", "F14"]
    n = info["n_poses"]
    assert sum(info["poses_by_family"].values()) == n  # every pose counted once
    assert info["bytes_in_memory"] == n * (19 * 3 * 4 + 19 * 4 * 4 + 4 + 4 + N_CAMERAS * 38 * 4)
    json.dumps(info)
