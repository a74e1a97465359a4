"""Blender tests: an isolated Blender user folder and a known, empty scene for every test.

``BLENDER_USER_RESOURCES`` must be set before bpy is first imported: Blender reads it once at
start-up, and without it these tests would install extensions into the real user's config.
Subprocesses started by the tests inherit it, so they see the same user folder.
"""

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

if "bpy" in sys.modules:
    raise RuntimeError(
        "bpy was imported before tests/blender/conftest.py could set BLENDER_USER_RESOURCES; "
        "import bpy inside tests or fixtures, never at collection time elsewhere"
    )

USER_RESOURCES = Path(tempfile.mkdtemp(prefix="pose_from_video-blender-"))
os.environ["BLENDER_USER_RESOURCES"] = str(USER_RESOURCES)
atexit.register(shutil.rmtree, USER_RESOURCES, ignore_errors=True)

_HERE = Path(__file__).resolve().parent


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """With bpy 4.5 the process can hang at exit, after every test has passed and pytest has
    reported: a static C++ object of the bpy module waits in its destructor on a condition
    variable that a worker thread still holds (gdb, 2026-12-17: ``GlobalState::~GlobalState``
    in ``__run_exit_handlers``; 5.x does not). So a run that loaded bpy 4.x ends here with
    ``os._exit`` and pytest's exit status, after what atexit would have removed."""
    bpy = sys.modules.get("bpy")
    if bpy is None or not _EXIT_STATUS or tuple(bpy.app.version) >= (5, 0, 0):
        return
    shutil.rmtree(USER_RESOURCES, ignore_errors=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS[-1])


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test in tests/blender needs bpy: mark it, so `-m "not blender"` skips them all."""
    for item in items:
        if _HERE in Path(item.path).resolve().parents:
            item.add_marker(pytest.mark.blender)


@pytest.fixture(autouse=True)
def empty_scene():
    """Start from Blender's factory startup file with no objects; enabled add-ons stay enabled."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    yield bpy.context.scene
