"""Video -> motion: joint markers on a Movie Clip, Blender's tracker, track files, the
knowledge base, the reconstruction into a new armature and its export.

``bridge`` converts the clip's tracks (``keyframes`` keeps its key frames and known 3D poses,
``result_link`` what a result armature keeps of its clip; the armature itself is
``armature.py``'s); ``properties`` holds the scene settings; ``markers``,
``prior_tracking`` (the pose-prior tracker's job), ``tracks_io``, ``kb``, ``reconstruct`` and
``export`` the operators; ``panels`` the Clip Editor's tab and the 3D View's result and
knowledge base; ``command`` the batch ``reconstruct`` sub-command of ``cli.py``.
"""

from . import export, kb, markers, panels, prior_tracking, properties, reconstruct, tracks_io

_MODULES = (properties, markers, prior_tracking, tracks_io, kb, reconstruct, export, panels)
CLASSES = tuple(cls for module in _MODULES for cls in module.CLASSES)
