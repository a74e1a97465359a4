"""The ``retarget`` sub-command of the headless CLI (``pose_from_video/cli.py``)::

    .venv/bin/python pose_from_video/cli.py retarget --result RESULT.blend|RESULT.npz \\
        --target RIG.blend:Armature [--preset mixamo|auto] --out OUT.blend [--fbx OUT.fbx]

Opens the rig's .blend, reads the result's canonical motion (a result armature in a .blend
written by ``reconstruct`` or the add-on — ``RESULT.blend:Object`` picks one of several — or a
``.npz`` written by ``SolveResult.save_npz``; a quadruped result armature's markers go onto an
animal rig through ``presets/quadruped/rigs``), maps the armature's bones (``--preset``, default
auto-detect with a name-pattern fallback), bakes the motion onto it as a new action (the rig's
own action is kept) and saves OUT.blend, optionally an FBX of the armature too. The rig's file
is not changed. Progress and reports go to stderr, a JSON summary (preset, unmapped joints, foot
skate before and after locking) to stdout; bad input exits 2 with one ``error: ...`` line.
``check`` reads and checks the command line before Blender is touched, ``run`` does the work
and returns the JSON summary (``cli.main`` runs the two).
"""

import argparse
from dataclasses import dataclass
from pathlib import Path

import addon_utils
import bpy

from ...core.errors import InputError
from ...core.retarget.transfer import RetargetConfig, retarget
from .. import armature
from ..batch import existing_path, output_path, run_operator, say
from ..quadruped import armature as quadruped_armature
from ..quadruped import retarget as quadruped_retarget
from ..video.export import FBX_ARMATURE_OPTIONS
from . import bake, bridge


def add_parser(subparsers) -> None:
    """The ``retarget`` sub-command and its options."""
    p = subparsers.add_parser(
        "retarget",
        help="a result's motion -> a new action on your own armature (.blend, optional FBX)",
        description="Retarget a reconstructed motion onto an armature of another .blend.",
    )
    p.add_argument(
        "--result", required=True, help="RESULT.blend[:Object] with a result armature, or .npz"
    )
    p.add_argument(
        "--target", required=True, help="RIG.blend:Armature (the armature object's name)"
    )
    p.add_argument(
        "--preset",
        default="auto",
        help="rig preset name (presets/rigs, user presets; presets/quadruped/rigs for a "
        "quadruped result) or auto",
    )
    p.add_argument("--out", required=True, help="the .blend to write")
    p.add_argument("--fbx", default=None, help="also write the retargeted armature as FBX")
    p.add_argument("--no-foot-lock", action="store_true", help="do not pin planted feet")
    p.add_argument(
        "--keep-source-scale", action="store_true", help="root path in the source's metres"
    )
    p.add_argument("--in-place", action="store_true", help="drop the horizontal root motion")
    p.set_defaults(check=check, run=run)


def split_blend_path(spec: str, what: str, name_required: bool) -> tuple[Path, str]:
    """'FILE.blend:Name' -> (Path, 'Name'); 'FILE.blend' -> (Path, '') unless a name is
    required. The file must exist."""
    path, sep, name = spec.rpartition(":")
    if not sep or not path.lower().endswith(".blend"):
        path, name = spec, ""
    if not path.lower().endswith(".blend"):
        raise InputError(f"expected {what} as FILE.blend:Name, got {spec!r}")
    if name_required and not name:
        raise InputError(f"expected {what} as FILE.blend:Name (an object's name), got {spec!r}")
    return existing_path(path, f"{what} .blend"), name


@dataclass(frozen=True)
class Request:
    """The command line checked: input and output paths, names and the core config."""

    rig_path: Path
    rig_name: str
    result_path: Path
    result_name: str
    out: Path
    fbx: Path | None
    preset: str
    config: RetargetConfig


def check(args: argparse.Namespace) -> Request:
    """The checked command line; InputError for missing files or bad paths."""
    rig_path, rig_name = split_blend_path(args.target, "--target", name_required=True)
    if args.result.lower().endswith(".npz"):
        result_path, result_name = existing_path(args.result, "--result .npz"), ""
    else:
        result_path, result_name = split_blend_path(args.result, "--result", False)
    out = output_path(args.out, ".blend file", ".blend")
    if out in (rig_path.resolve(), result_path.resolve()):
        raise InputError(f"expected --out other than the input files, got {args.out!r}")
    config = RetargetConfig(
        keep_source_scale=args.keep_source_scale,
        in_place=args.in_place,
        foot_lock=not args.no_foot_lock,
    )
    fbx = output_path(args.fbx, "FBX file", ".fbx")
    return Request(rig_path, rig_name, result_path, result_name, out, fbx, args.preset, config)


def run(request: Request) -> dict:
    """Rig .blend + result -> new action -> OUT.blend (+ FBX); the summary."""
    run_operator(bpy.ops.wm.open_mainfile, filepath=str(request.rig_path), load_ui=False)
    report = _retarget(request)
    if request.fbx is not None:
        _export_fbx(bpy.data.objects[report["armature"]], request.fbx)
        say(f"wrote {request.fbx}")
    run_operator(bpy.ops.wm.save_as_mainfile, filepath=str(request.out), copy=True)
    say(f"wrote {request.out}")
    return {"out": str(request.out), "fbx": str(request.fbx) if request.fbx else None, **report}


def _retarget(request: Request) -> dict:
    """In the opened rig file: the source, the bone map, the retarget and its bake; a summary."""
    scene = bpy.context.scene
    target = bpy.data.objects.get(request.rig_name)
    if target is None:
        armatures = sorted(o.name for o in bpy.data.objects if o.type == "ARMATURE")
        raise InputError(
            f"expected an object {request.rig_name!r} in {request.rig_path.name}, got armatures "
            f"{armatures}"
        )
    if request.result_path.suffix.lower() == ".npz":
        fps = armature.fps_from_scene(scene)
        source = bridge.source_from_npz(request.result_path, scene.frame_start, fps)
    else:
        source = _source_from_blend(request.result_path, request.result_name)
    if isinstance(source, quadruped_retarget.QuadrupedSource):
        return _retarget_quadruped(request, source, target)
    rig = bridge.target_rig_from_armature(target, world=True)
    bone_map = bridge.bone_map_for(target, request.preset)
    say(
        f"'{target.name}': {len(bone_map.bones)} of {len(rig.names)} bones mapped "
        f"({bone_map.preset}); {len(source.positions)} frames from {source.name}"
    )
    result = retarget(source.positions, source.fps, rig, bone_map, request.config)
    action = bake.bake_retarget(target, result, source, bone_map)
    stored = action[bake.RETARGET_PROP].get("constraint_error")
    constraint_error = stored.to_dict() if stored is not None else None
    scene.frame_start = int(source.frames[0])
    scene.frame_end = int(round(source.frames[-1]))
    if constraint_error is not None and constraint_error["rotation_deg"] > 1.0:
        say(
            f"warning: constraints keep the mapped bones up to "
            f"{constraint_error['rotation_deg']:.1f} degrees off the motion"
        )
    if result.unmapped_joints:
        say(f"unmapped canonical joints: {', '.join(result.unmapped_joints)}")
    return {
        "armature": target.name,
        "action": action.name,
        "preset": bone_map.preset,
        "n_frames": int(result.rotations.shape[0]),
        "mapped_bones": len(bone_map.bones),
        "unmapped_joints": list(result.unmapped_joints),
        "root_scale": round(result.scale, 4),
        "foot_skate_cm": {k: [round(v, 3) for v in pair] for k, pair in result.skate_cm.items()},
        "constraint_error": constraint_error,
    }


def _retarget_quadruped(request: Request, source, target: bpy.types.Object) -> dict:
    """A quadruped result onto an animal rig (a quadruped rig preset, detected or by names)."""
    scene = bpy.context.scene
    action, result, bone_map = quadruped_retarget.retarget_quadruped_onto(
        source, target, request.config, request.preset
    )
    say(quadruped_retarget.summary(result, source.name, target.name, action.name))
    stored = action[bake.RETARGET_PROP].get("constraint_error")
    scene.frame_start = int(source.frames[0])
    scene.frame_end = int(round(source.frames[-1]))
    return {
        "armature": target.name,
        "action": action.name,
        "preset": bone_map.preset,
        "marker_set": source.marker_set.name,
        "n_frames": int(result.rotations.shape[0]),
        "mapped_bones": len(bone_map.bones),
        "unmapped_joints": list(result.unmapped_joints),
        "root_scale": round(result.scale, 4),
        "foot_skate_cm": {k: [round(v, 3) for v in pair] for k, pair in result.skate_cm.items()},
        "constraint_error": stored.to_dict() if stored is not None else None,
    }


def _source_from_blend(path: Path, name: str):
    """The motion of a result armature (human: a SourceMotion, quadruped: a QuadrupedSource,
    its markers as solved) of another .blend, linked for the read and unlinked after (nothing
    of it stays in the rig's file)."""
    before = set(bpy.data.libraries)
    with bpy.data.libraries.load(str(path), link=True) as (data_from, data_to):
        available = list(data_from.objects)
        if name and name not in available:
            raise InputError(f"expected an object {name!r} in {path.name}, got {available}")
        data_to.objects = [name] if name else available
    try:
        found = [
            o
            for o in data_to.objects
            if armature.is_result_armature(o) or quadruped_armature.is_quadruped_armature(o)
        ]
        if not found:
            raise InputError(
                f"expected a result armature made by Pose from Video in {path.name}, got "
                f"objects {available}"
            )
        if len(found) > 1:
            raise InputError(
                f"expected one result armature in {path.name}, got {[o.name for o in found]}: "
                f"pick one with {path.name}:NAME"
            )
        if quadruped_armature.is_quadruped_armature(found[0]):
            source = quadruped_retarget.quadruped_source(found[0], evaluated=False)
        else:
            source = bridge.source_from_result_armature(found[0])
    finally:
        for library in set(bpy.data.libraries) - before:
            bpy.data.libraries.remove(library)
    return source


def _export_fbx(obj: bpy.types.Object, path: Path) -> None:
    """The armature and its new action as FBX (the scene's frame range covers the action)."""
    if not hasattr(bpy.ops.export_scene, "fbx"):
        addon_utils.enable("io_scene_fbx", default_set=False)
    if not hasattr(bpy.ops.export_scene, "fbx"):
        raise InputError("expected Blender's bundled FBX exporter, got none (io_scene_fbx)")
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(o == obj)
    view_layer.objects.active = obj
    with bpy.context.temp_override(selected_objects=[obj], active_object=obj, object=obj):
        run_operator(bpy.ops.export_scene.fbx, filepath=str(path), **FBX_ARMATURE_OPTIONS)
