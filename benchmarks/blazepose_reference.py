"""A neural detector's 2D on a real clip, for benchmarks only: BlazePose's 33 landmarks per frame.

The shared real clip has no 3D truth. A neural 2D detector is the pseudo-truth against which
the benchmarks measure tracking survival on it and the projection of untracked joints
(``benchmarks/bench_real_clip.py``). This script is a development tool and never ships: it needs
MediaPipe 0.10.14 (the last release whose wheel bundles the pose models, so nothing is
downloaded at run time), which is not a dependency of the extension or of the test suite. Its
own venv, Python 3.11:

    python3.11 -m venv /tmp/venvs/mp
    /tmp/venvs/mp/bin/pip install mediapipe==0.10.14 "numpy<2" opencv-python-headless==4.11.0.86
    /tmp/venvs/mp/bin/python benchmarks/blazepose_reference.py \\
        ../shared/data/video/hybrik_taiji.mp4 --out out/real/taiji_blazepose.json

The output is the BlazePose JSON that ``python -m core tracks import`` reads
(``core/formats/blazepose.py``): ``{"frames": [[[x, y, z, visibility] * 33] or [], ...],
"image_size": [w, h], "fps": fps, "source": ...}``, x and y normalised to the image.
"""

import argparse
import json
import time
from pathlib import Path

import cv2


def detect(video: Path, start: int, stop: int | None, complexity: int) -> dict:
    """BlazePose landmarks of frames [start, stop) of ``video``: the JSON document above."""
    import mediapipe as mp  # the development venv only

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise SystemExit(f"{video}: expected a video OpenCV can read, got one it cannot open")
    fps = cap.get(cv2.CAP_PROP_FPS)
    size = [int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))]
    cap.set(cv2.CAP_PROP_POS_FRAMES, start)
    frames = []
    pose = mp.solutions.pose.Pose(static_image_mode=False, model_complexity=complexity)
    index = start
    while stop is None or index < stop:
        ok, bgr = cap.read()
        if not ok:
            break
        found = pose.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).pose_landmarks
        marks = [] if found is None else found.landmark
        frames.append([[m.x, m.y, m.z, m.visibility] for m in marks])
        index += 1
    return {
        "frames": frames,
        "image_size": size,
        "fps": fps,
        "source": f"{video.name} frames {start}-{index - 1}, MediaPipe Pose {complexity}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--stop", type=int, default=None)
    ap.add_argument("--complexity", type=int, default=1, choices=(0, 1))
    args = ap.parse_args()
    t0 = time.perf_counter()
    doc = detect(args.video, args.start, args.stop, args.complexity)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc))
    seen = sum(1 for f in doc["frames"] if f)
    print(
        f"{args.out}: {len(doc['frames'])} frames, a person in {seen}, "
        f"{time.perf_counter() - t0:.1f} s"
    )


if __name__ == "__main__":
    main()
