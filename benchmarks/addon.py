"""The checkout's add-on made importable for the Blender benchmarks (bpy as a module): its
``pose_from_video/_standalone.py`` run once, as the scripts in ``scripts/`` do."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def install() -> None:
    """Load ``pose_from_video/_standalone.py`` and call its ``install()``."""
    spec = importlib.util.spec_from_file_location(
        "_pose_from_video_standalone", ROOT / "pose_from_video" / "_standalone.py"
    )
    standalone = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(standalone)
    standalone.install()
