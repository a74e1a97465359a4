"""Render training images for the 2D joint detector: mannequins posed from MoCap frames of the
knowledge base's training clips, under random cameras, colours and backgrounds::

    OPENBLAS_NUM_THREADS=1 nice -n 10 .venv/bin/python scripts/render_detector_training.py
        [--out out/detector_renders] [--count 1000] [--seed 0] [--backgrounds 0:300]
        [--background-people avoid|keep] [--mocap ../shared/data/cmu_bvh ...]

Each image is one MoCap frame drawn in the demo renderer's ``realistic`` style
(``pose_from_video.demo_render``: capsule mannequin, perspective camera; needs the bpy module)
with a random azimuth (0-360 degrees), elevation (-5 to 35; 2 to 35 above a floor) and camera
distance (3-8 m); random clothes, skin, shoe and floor colours (a quarter of the images keep the
renderer's own colours, and its floor), a floor in half of the others; rendered with a
transparent film and composited: resized so that its farthest two joints are 80-200 pixels
apart (log-uniform; LSP's people: 63-174, median 117), turned by up to 15 degrees (not with a
floor), at a random place of a canvas 1.2-2.4 times that size (cut to the render where a floor
reaches its border), over a random crop of an LSP training image (``--backgrounds``, never a
held-out one; by default only beside, above or below its annotated person,
``--background-people avoid``: a real person in the background is a negative example for the
forest) or, in a quarter of the images (and where no such strip is 32 px wide), a plain colour;
saved as a JPEG of quality 60-95, as LSP's photos are.

The poses: every clip of the knowledge base's MoCap folders except the six validation and test
clips the knowledge bases leave out (``HELD_OUT``) and every clip of the CMU subjects 02, 09 and
13 (whose walks, runs and jumps benchmarks/bench_pixels.py renders); each image picks a clip id at
random (each id equally likely, whichever conversions of it exist), one of its files and a frame.

Written to ``--out``: ``images/r00000.jpg`` ... and ``joints.npz`` with ``joints`` (count, 14, 2)
pixels and ``visible`` (count, 14) (False for a joint outside the image) in LSP's joint order
(``core.detect.lsp``; the head top is the top of the mannequin's head, ``lsp_joints``),
``clip`` and ``frame`` per image, and ``metadata`` (JSON: the command, seed,
ranges). Deterministic for one seed: every random draw comes from ``np.random.default_rng(seed)``
in image order; an image already on disk is not rendered again (delete the folder to redo it).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.addon import install as install_addon  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
MOCAP = [DATA / "cmu_bvh", DATA / "cmu_deepmimic", DATA / "deepmimic", DATA / "human_other"]
LSP = DATA / "images2d" / "lsp_subset"
HELD_OUT = (
    "cmu_02_01",
    "cmu_07_02",
    "cmu_09_03",
    "cmu_13_11",
    "cmu_49_06",
    "humanoid3d_dance_a",
    "cmu_02_*",
    "cmu_09_*",
    "cmu_13_*",
)
"""Clip ids (glob patterns) no image is posed from: the knowledge bases' six validation and test
clips and the whole CMU subjects 02, 09 and 13."""
RENDER_SIZE = (320, 320)
EXTENT_PX = (80.0, 200.0)
CANVAS = (1.2, 2.4)
ROLL_DEG = 15.0
FRAMING = 2.6  # the figure spans ~1/2.6 of the render: room for the canvas around it


def pose_pool(roots, fps: float = 10.0) -> dict[str, list[np.ndarray]]:
    """{clip id: [(n_frames, 19, 3) positions of each file of it]} of the training clips."""
    from core.ingest.mocap import load_library

    clips, _ = load_library(roots, fps=fps, exclude=HELD_OUT)
    pool: dict[str, list[np.ndarray]] = {}
    for clip in clips:
        pool.setdefault(clip.meta["clip_id"], []).append(clip.positions)
    leaked = [c for c in pool if c.startswith(("cmu_02_", "cmu_09_", "cmu_13_"))]
    if leaked or set(pool) & set(HELD_OUT):
        raise RuntimeError(f"held-out clips in the pose pool: {leaked}")
    return dict(sorted(pool.items()))


def draw_shot(rng: np.random.Generator, pool: dict, n_backgrounds: int) -> dict:
    """One image's random choices (pose, camera, colours, placement, background)."""
    ids = list(pool)
    clip = ids[rng.integers(len(ids))]
    files = pool[clip]
    f = int(rng.integers(len(files)))
    frame = int(rng.integers(len(files[f])))
    own_colours = rng.random() < 0.25
    floor = bool(own_colours or rng.random() < 0.5)
    hue = rng.random()
    clothes = (
        cv2.cvtColor(
            np.array([[[hue * 179, rng.uniform(60, 230), rng.uniform(30, 200)]]], np.uint8),
            cv2.COLOR_HSV2RGB,
        )[0, 0]
        / 255.0
    )
    tone = rng.uniform(0.25, 1.0)
    ground = rng.uniform(0.05, 0.5, 3)
    return {
        "clip": clip,
        "file": f,
        "frame": frame,
        "azimuth": float(rng.uniform(0.0, 360.0)),
        "elevation": float(rng.uniform(2.0 if floor else -5.0, 35.0)),  # above a floor
        "distance": float(rng.uniform(3.0, 8.0)),
        "palette": {}
        if own_colours
        else {
            "clothes": tuple(float(c) ** 2.2 for c in clothes),
            "skin": (0.62 * tone, 0.36 * tone, 0.24 * tone),
            "shoes": tuple(float(c) for c in rng.uniform(0.0, 0.06, 3)),
            "floor": tuple(float(c) for c in ground),
            "floor_dark": tuple(float(c) for c in ground * rng.uniform(0.4, 0.8)),
        },
        "floor": floor,
        "extent": float(np.exp(rng.uniform(*np.log(EXTENT_PX)))),
        "canvas": rng.uniform(*CANVAS, 2),
        "place": rng.uniform(0.3, 0.7, 2),
        "roll": float(rng.uniform(-ROLL_DEG, ROLL_DEG)),  # 0 with a floor (composite)
        "plain": bool(rng.random() < 0.25),
        "background": int(rng.integers(n_backgrounds)),
        "crop": rng.uniform(0.0, 1.0, 4),
        "flip_background": bool(rng.random() < 0.5),
        "colour": rng.uniform(0, 255, 3),
        "quality": int(rng.integers(60, 96)),
    }


def free_region(size: tuple[int, int], person) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) of an image of ``size`` (w, h): the whole image without a ``person``
    box (None), else the largest strip beside, above or below the box (None if its shorter
    side is under 32 px)."""
    iw, ih = size
    if person is None:
        return (0, 0, iw, ih)
    bx0, by0, bx1, by1 = (int(v) for v in np.clip(person, 0, [iw, ih, iw, ih]))
    strips = [(0, 0, bx0, ih), (bx1, 0, iw, ih), (0, 0, iw, by0), (0, by1, iw, ih)]
    best = max(strips, key=lambda r: (r[2] - r[0]) * (r[3] - r[1]))
    return best if min(best[2] - best[0], best[3] - best[1]) >= 32 else None


def background(shot: dict, size: tuple[int, int], images: list) -> np.ndarray:
    """(h, w, 3) uint8 BGR: a random crop (at least 40 % of each side) of an LSP training
    image's region without its annotated person (``free_region``) resized to ``size`` (w, h),
    or a plain colour."""
    w, h = size
    path, person = images[shot["background"]]
    image = None if shot["plain"] else cv2.imread(str(path), cv2.IMREAD_COLOR)
    region = None if image is None else free_region(image.shape[1::-1], person)
    if region is None:
        return np.broadcast_to(shot["colour"].astype(np.uint8), (h, w, 3)).copy()
    rx0, ry0, rx1, ry1 = region
    iw, ih = rx1 - rx0, ry1 - ry0
    a, b, c, d = shot["crop"]
    cw, ch = max(8, round(iw * (0.4 + 0.6 * a))), max(8, round(ih * (0.4 + 0.6 * b)))
    x0, y0 = rx0 + round((iw - cw) * c), ry0 + round((ih - ch) * d)
    crop = image[y0 : y0 + ch, x0 : x0 + cw]
    if shot["flip_background"]:
        crop = cv2.flip(crop, 1)
    return cv2.resize(crop, (w, h), interpolation=cv2.INTER_AREA if cw > w else cv2.INTER_LINEAR)


def composite(rgba: np.ndarray, joints: np.ndarray, shot: dict, images: list):
    """The rendered figure (h, w, 4 uint8 BGRA, straight alpha) resized, turned and placed on
    its background; its joints (14, 2) moved with it.

    Returns
    -------
    image : (H, W, 3) uint8 BGR; joints : (14, 2) pixels; visible : (14,) bool inside the image.
    """
    extent = max(np.linalg.norm(joints[:, None] - joints[None], axis=2).max(), 1.0)
    scale = shot["extent"] / extent
    w, h = (int(np.clip(round(shot["extent"] * c), 96, 820)) for c in shot["canvas"])
    centre = 0.5 * (joints.min(axis=0) + joints.max(axis=0))
    target = np.array([w, h]) * shot["place"]
    roll = 0.0 if shot["floor"] else shot["roll"]  # a turned floor would show its corners
    full = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), roll, scale)
    full[:, 2] += target - centre
    moved = joints @ full[:, :2].T + full[:, 2]
    alpha = rgba[..., 3:4].astype(np.float32) / 255.0
    layer = np.concatenate([rgba[..., :3].astype(np.float32) * alpha, alpha * 255], axis=2)
    turn = full
    if scale < 1.0:  # shrink by area-averaging first, then only turn and move
        layer = cv2.resize(layer, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        small = (float(centre[0] * scale), float(centre[1] * scale))
        turn = cv2.getRotationMatrix2D(small, roll, 1.0)
        turn[:, 2] += target - centre * scale
    layer = cv2.warpAffine(layer, turn, (w, h), flags=cv2.INTER_LINEAR)
    base = background(shot, (w, h), images).astype(np.float32)
    cover = layer[..., 3:4] / 255.0
    out = np.clip(layer[..., :3] + base * (1.0 - cover), 0, 255).astype(np.uint8)
    if shot["floor"]:  # the floor ends where the render does: keep the image inside it
        corners = np.array([[0.0, 0.0], rgba.shape[1::-1]]) @ full[:, :2].T + full[:, 2]
        x0, y0 = np.maximum(np.ceil(corners.min(axis=0)), 0).astype(int)
        x1, y1 = np.minimum(np.floor(corners.max(axis=0)), (w, h)).astype(int)
        out, moved = out[y0:y1, x0:x1], moved - (x0, y0)
        h, w = out.shape[:2]
    _, jpeg = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, shot["quality"]])
    visible = (moved[:, 0] >= 0) & (moved[:, 0] <= w - 1) & (moved[:, 1] >= 0)
    visible &= moved[:, 1] <= h - 1
    return jpeg, moved, visible


def lsp_joints(points: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The 14 LSP joints (14, 2) of a render's projected canonical joints (19, 2); LSP's head
    top is the top of the mannequin's head sphere, as an annotator marks it: beyond the head
    sphere's centre (``demo_mannequin.PARTS``) by its radius along the neck -> head line, placed
    on the projected line by the 3D joints (19, 3) (the sphere's centre is at the canonical
    head's 1.3 x its distance from the neck, its top ~1.8 x; LSP's at 2.3 x, redetect's
    ``LSP_BONE_SCALE``)."""
    from core.body.canonical import CANONICAL_JOINTS
    from core.detect.joints import CANONICAL_OF_LSP
    from core.detect.lsp import LSP_JOINTS
    from pose_from_video import demo_mannequin

    rows = [CANONICAL_JOINTS.index(CANONICAL_OF_LSP[n]) for n in LSP_JOINTS]
    neck, head = CANONICAL_JOINTS.index("neck"), CANONICAL_JOINTS.index("head")
    (_, _, radius, _, _, along) = next(p for p in demo_mannequin.PARTS if p[0] == "head")
    reach = along + radius / max(np.linalg.norm(positions[head] - positions[neck]), 1e-6)
    joints = points[rows].copy()
    joints[LSP_JOINTS.index("head_top")] = points[neck] + reach * (points[head] - points[neck])
    return joints


def render_one(shot: dict, pool: dict, folder: Path):
    """Render the shot's pose alone (transparent film): (h, w, 4) BGRA and its (14, 2) LSP
    joints."""
    from pose_from_video.demo_render import RenderSettings, render_figure_video

    positions = pool[shot["clip"]][shot["file"]][shot["frame"]][None]
    settings = RenderSettings(
        n_frames=1,
        size=RENDER_SIZE,
        positions=positions,
        azimuth_deg=shot["azimuth"],
        elevation_deg=shot["elevation"],
        style="realistic",
        camera_distance=shot["distance"],
        motion_blur=False,
        framing=FRAMING,
        palette=shot["palette"],
        floor=shot["floor"],
        transparent=True,
    )
    video = render_figure_video(folder, settings)
    rgba = cv2.imread(str(video.first_frame), cv2.IMREAD_UNCHANGED)
    return rgba, lsp_joints(video.skeleton_points[0], positions[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "detector_renders")
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backgrounds", default="0:300", help="LSP training images, start:stop")
    parser.add_argument("--mocap", type=Path, nargs="+", default=MOCAP)
    parser.add_argument(
        "--background-people",
        choices=("avoid", "keep"),
        default="avoid",
        help="crop backgrounds beside the LSP image's annotated person (avoid) or anywhere",
    )
    args = parser.parse_args(argv)
    start, stop = (int(v) for v in args.backgrounds.split(":"))
    if not 0 <= start < stop <= 300:
        parser.error(
            f"expected --backgrounds within the LSP training images 0:300, got {start}:{stop}"
        )
    install_addon()
    from core.detect.lsp import read_lsp

    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    pool = pose_pool(args.mocap)
    print(f"{len(pool)} training clip ids, {sum(len(v) for v in pool.values())} files, "
          f"loaded in {time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
    lsp = read_lsp(LSP)
    images = []
    for i in range(start, stop):
        seen = lsp.joints[i][lsp.visible[i]]
        low, high = seen.min(axis=0), seen.max(axis=0)
        grow = 0.25 * (high - low) + 10.0  # the limbs' and head's flesh beyond the joints
        person = np.concatenate([low - grow, high + grow])
        images.append((lsp.images[i], person if args.background_people == "avoid" else None))
    rng = np.random.default_rng(args.seed)
    shots = [draw_shot(rng, pool, len(images)) for _ in range(args.count)]
    folder = args.out / "images"
    folder.mkdir(parents=True, exist_ok=True)
    joints = np.zeros((args.count, 14, 2))
    visible = np.zeros((args.count, 14), bool)
    truth = args.out / "truth"
    truth.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    for i, shot in enumerate(shots):
        path, saved = folder / f"r{i:05d}.jpg", truth / f"r{i:05d}.npy"
        if not (path.is_file() and saved.is_file()):
            rgba, points = render_one(shot, pool, args.out / "render")
            jpeg, moved, seen = composite(rgba, points, shot, images)
            path.write_bytes(jpeg.tobytes())
            np.save(saved, np.column_stack([moved, seen]))
        z = np.load(saved)
        joints[i], visible[i] = z[:, :2], z[:, 2] > 0.5
        if (i + 1) % 50 == 0:
            print(f"{i + 1}/{args.count} images, {time.perf_counter() - t0:.0f} s", flush=True)
    metadata = {
        "command": " ".join(
            ["scripts/render_detector_training.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "seed": args.seed,
        "count": args.count,
        "backgrounds": f"LSP images {start}..{stop - 1} (0-based)",
        "background_people": args.background_people,
        "excluded_clips": list(HELD_OUT),
        "clip_ids": len(pool),
        "render_size": list(RENDER_SIZE),
        "extent_px": list(EXTENT_PX),
    }
    np.savez(
        args.out / "joints.npz",
        joints=joints,
        visible=visible,
        clip=np.array([s["clip"] for s in shots]),
        frame=np.array([s["frame"] for s in shots]),
        metadata=np.array(json.dumps(metadata, sort_keys=True)),
    )
    print(f"wrote {args.count} images to {folder} and {args.out / 'joints.npz'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
