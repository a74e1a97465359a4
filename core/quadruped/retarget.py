"""Retarget a quadruped's marker motion onto an animal rig, by direct computation.

The target is a core ``TargetRig`` (its bones' rest matrices, as for human rigs) with a
``QuadrupedBoneMap`` (``rig_map.py``): the hips bone carrying the body, neck / head / tail
groups and, per leg, three groups from the shoulder (hip) joint to the elbow (stifle), to the
wrist (hock) and to the paw. The source is a marker set's positions (``markers.py``) and its
``[chains]``: each leg's markers from its root (withers / sacrum) to its paw, neck and tail.

- Scale: the ratio ``leg`` of the rig's summed leg lengths (segment chords, elbow / stifle to
  paw) to the source's (median marker distances along the leg chains, the same joints). The
  body path's travel from the first frame scales by it ("keep source scale": 1); "in place"
  drops the travel.
- Body (rest alignment): the centre of the four leg roots follows the source's centre (the
  withers-sacrum midpoint) with heights scaled by ``leg`` above the floors (the rig's lowest
  rest paw, the source paws' 2nd percentile), raised by the difference of the standing heights
  (the rig's rest, the source's 90th percentile), so a standing source gives the rig its rest
  height whatever the two bodies' proportions (a rig whose rest pose does not stand, such as a
  BVH skeleton's offsets, has its ground at z = 0 and no raise). The body starts where the
  rig stands and travels as the source does. It goes down where the legs could not reach
  their paw goals (a straight-legged rig after a bent-legged source). The hips turn with the
  source's heading and with its pitch relative to its median pitch, so a rig whose rest body
  is pitched keeps that.
- Neck, head, tail: each group (its first bone's head to its last bone's tail) aims along the
  source segment (withers -> neck, neck -> head, sacrum -> tail), whatever its rest pose.
- Legs: the paw goal is the source paw relative to the source centre, scaled by ``leg``,
  placed on the rig's centre (heights absolute above the floor), shifted along the body by the
  difference of the leg roots' places (the rig's shoulder joint is not under its withers); the
  upper group aims at the mapped elbow (stifle) for the bend, the middle and lower groups take
  the source's segment directions, and a two-bone IK of upper + middle
  (``core.retarget.foot_lock.two_bone_ik``) puts the wrist where the lower group reaches the
  paw goal exactly (when the leg is long enough).
- Foot locking (four paws): contacts from the source paws' height and speed
  (``foot_lock.detect_contacts``); the body travels with its planted paws and each planted paw
  goal is pinned to its contact's mean position, faded in and out (``foot_lock.lock_offsets``).

Returns the human retarget's ``RetargetResult`` so the bake is shared, with quadruped meanings:
``joint_positions`` the rig's paws (F, 4, 3) as posed, ``contacts`` (F, 4), ``skate_cm`` per leg
(before, after locking), ``unmapped_joints`` the body parts no bone follows.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..retarget import foot_lock
from ..retarget.foot_lock import rotation_between
from ..retarget.transfer import RetargetConfig, RetargetResult, TargetRig, pose_basis
from .markers import LEGS, MarkerSet
from .normalisation import rotation_z
from .rig_map import QuadrupedBoneMap

FRONT = LEGS[:2]
_STANDING_PERCENTILE = 90.0  # of the source centre's height above its floor: standing


@dataclass(frozen=True, eq=False)
class _Leg:
    """One leg of the rig: group first-bone indices, rest points R, E, W, P (3,) each."""

    firsts: tuple[int, int, int]
    bones: tuple[tuple[int, ...], ...]
    points: np.ndarray  # (4, 3): root, elbow, wrist, paw at rest

    @property
    def lengths(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1)


@dataclass(frozen=True, eq=False)
class _Plan:
    """What the pose needs per frame: body, goals and source directions (all (F, ...))."""

    centre: np.ndarray  # (F, 3) the rig's leg-root centre
    body: np.ndarray  # (F, 3, 3) rest -> current rotation of the rig's body
    goals: np.ndarray  # (F, 4, 3) paw goals (locked)
    elbows: np.ndarray  # (F, 4, 3) mapped middle joints (NaN: none in the source)
    middle: np.ndarray  # (F, 4, 3) source middle-segment directions (NaN: none)
    lower: np.ndarray  # (F, 4, 3) source lower-segment directions (NaN: none)
    parts: dict  # "neck" | "head" | "tail" -> (F, 3) source directions


def retarget_quadruped(
    positions: np.ndarray,
    fps: float,
    marker_set: MarkerSet,
    rig: TargetRig,
    bone_map: QuadrupedBoneMap,
    config: RetargetConfig | None = None,
) -> RetargetResult:
    """Pose ``rig`` after a quadruped's marker motion.

    Parameters
    ----------
    positions : (F, n_markers, 3) marker positions in world space (metres, Z up), the marker
        set's order, no NaN (e.g. read back from a marker armature).
    fps : the source's frame rate (for contact speeds).
    marker_set : the source's markers, with ``[chains]``.
    rig : the target's rest pose in world placement.
    bone_map : the rig's quadruped bone map.
    config : scaling, in place and foot locking settings (thresholds on the source's paws).

    Returns
    -------
    RetargetResult (quadruped meanings: see the module docstring).
    """
    config = config or RetargetConfig()
    src = _checked_source(positions, marker_set)
    legs = [_rig_leg(rig, bone_map, leg) for leg in LEGS]
    chains = [np.array(marker_set.index(marker_set.chains[leg])) for leg in LEGS]
    leg_ratio = _leg_ratio(legs, src, chains)
    scale = 1.0 if config.keep_source_scale else leg_ratio
    body = _body(src, chains, legs, leg_ratio, scale, config.in_place)
    contacts = np.stack(
        [
            foot_lock.detect_contacts(
                src[:, c[-1]], fps, config.contact_height, config.contact_speed
            )
            for c in chains
        ],
        axis=1,
    )
    goals = _paw_goals(src, chains, body, leg_ratio, -1)
    before = goals
    if config.foot_lock and contacts.any():
        if not config.in_place:
            shift = _root_shift(goals, contacts)
            body["centre"] = body["centre"] + shift
            goals = goals + shift[:, None]
        goals = _locked(goals, contacts, config.blend_frames)
    lower = _directions(src, chains, "lower")
    body["centre"] = body["centre"] - _reach_drop(legs, body, goals, lower, config.blend_frames)
    plan = _Plan(
        centre=body["centre"],
        body=body["rotation"],
        goals=goals,
        elbows=_paw_goals(src, chains, body, leg_ratio, 1),
        middle=_directions(src, chains, "middle"),
        lower=lower,
        parts=_part_directions(src, marker_set),
    )
    pose = _pose_rig(rig, bone_map, legs, plan)
    rotations, locations = pose_basis(rig, pose)
    paws = np.stack([_tail(rig, pose, leg.bones[2][-1]) for leg in legs], axis=1)
    mapped = np.isin(rig.names, [*bone_map.bones, bone_map.hips, bone_map.root])
    return RetargetResult(
        bone_names=rig.names,
        rotations=rotations,
        locations=locations,
        matrices=pose,
        keyed=_with_ancestors(rig, mapped),
        mapped=mapped,
        joint_positions=paws,
        contacts=contacts,
        skate_cm={
            leg: (
                foot_lock.foot_skate_cm(before[:, k], contacts[:, k]),
                foot_lock.foot_skate_cm(paws[:, k], contacts[:, k]),
            )
            for k, leg in enumerate(LEGS)
        },
        scale=float(scale),
        unmapped_joints=bone_map.unmapped_parts(),
    )


def _checked_source(positions: np.ndarray, marker_set: MarkerSet) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (marker_set.n_markers, 3) or p.shape[0] < 1:
        raise InputError(
            f"expected source marker positions of shape (n_frames, {marker_set.n_markers}, 3) "
            f"for marker set {marker_set.name!r}, got {p.shape}"
        )
    if not np.all(np.isfinite(p)):
        raise InputError("expected finite source marker positions, got NaN or inf")
    missing = [leg for leg in LEGS if leg not in marker_set.chains]
    if missing:
        raise InputError(
            f"{marker_set.path or marker_set.name}: expected [chains] for the legs {list(LEGS)}"
            f" to retarget, missing {missing}"
        )
    return p


def _rig_leg(rig: TargetRig, bone_map: QuadrupedBoneMap, leg: str) -> _Leg:
    groups = tuple(tuple(rig.index(b) for b in g) for g in bone_map.legs[leg])
    heads, tails = rig.heads, rig.tails
    points = np.array(
        [heads[groups[0][0]], heads[groups[1][0]], heads[groups[2][0]], tails[groups[2][-1]]]
    )
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if np.any(lengths < 1e-6):
        raise InputError(
            f"expected the {leg.replace('_', ' ')} leg's bones {bone_map.legs[leg]} to run from "
            f"joint to joint, got a segment of length {lengths.min():.2g}"
        )
    return _Leg(tuple(g[0] for g in groups), groups, points)


def _leg_ratio(legs: list[_Leg], src: np.ndarray, chains) -> float:
    """The rig's leg length over the source's: elbow (stifle) to paw on both when every source
    leg has its middle joints (the source's first segment starts at the withers / sacrum, not
    at a shoulder or hip joint), else the whole legs."""
    full = all(len(c) == 4 for c in chains)
    rig = sum(float(leg.lengths[1:].sum() if full else leg.lengths.sum()) for leg in legs)
    source = 0.0
    for chain in chains:
        d = np.linalg.norm(np.diff(src[:, chain], axis=1), axis=-1)  # (F, n_segments)
        source += float(np.median(d, axis=0)[1 if full else 0 :].sum())
    return rig / max(source, 1e-9)


def _floor(points: np.ndarray) -> float:
    return float(np.percentile(points[..., 2], 2.0))


def _body(src, chains, legs, leg_ratio, scale, in_place) -> dict:
    """The rig's body over time: leg-root centre (F, 3), rotation (F, 3, 3), the source's
    centre (F, 3) and body frames (F, 3, 3), the floors and the standing offset."""
    front = 0.5 * (src[:, chains[0][0]] + src[:, chains[1][0]])
    hind = 0.5 * (src[:, chains[2][0]] + src[:, chains[3][0]])
    centre = 0.5 * (front + hind)
    forward = front - hind
    heading = np.arctan2(forward[:, 1], forward[:, 0])
    pitch = np.arctan2(forward[:, 2], np.hypot(forward[:, 0], forward[:, 1]))
    pitch_ref = float(np.median(pitch))
    source_frame = rotation_z(heading) @ _pitch(pitch - pitch_ref)  # (F, 3, 3)
    roots = np.array([leg.points[0] for leg in legs])
    rest_centre = roots.mean(axis=0)
    rest_forward = roots[:2].mean(axis=0) - roots[2:].mean(axis=0)
    rest_heading = float(np.arctan2(rest_forward[1], rest_forward[0]))
    rotation = source_frame @ rotation_z(-rest_heading)
    src_floor = _floor(src[:, [c[-1] for c in chains]])
    standing = np.percentile(centre[:, 2] - src_floor, _STANDING_PERCENTILE)
    if _stands(legs):
        rig_floor = float(min(leg.points[3, 2] for leg in legs))
        lift = (rest_centre[2] - rig_floor) - leg_ratio * standing
    else:  # a rest pose that is not standing (a BVH's offsets): the ground at z = 0
        rig_floor, lift = 0.0, 0.0
    start = centre[0] * np.array([1.0, 1.0, 0.0])
    out = np.empty_like(centre)
    out[:, :2] = rest_centre[:2] + scale * (centre[:, :2] - start[:2])
    if in_place:
        out[:, :2] = rest_centre[:2]
    out[:, 2] = rig_floor + leg_ratio * (centre[:, 2] - src_floor) + lift
    unit = rest_forward / np.linalg.norm(rest_forward)
    return {
        "centre": out,
        "rotation": rotation,
        "source_centre": centre,
        "source_frame": source_frame,
        "lift": lift,
        "forward": _horizontal(rotation @ unit),  # (F, 3) the body's way along the ground
        "root_offsets": (roots - rest_centre) @ unit,  # (4,) along the body, rig
        "half_body": 0.5 * float(np.median(np.linalg.norm(forward, axis=1))),
    }


def _horizontal(vectors: np.ndarray) -> np.ndarray:
    """Unit vectors (F, 3) of the horizontal parts of ``vectors`` (F, 3)."""
    flat = vectors * np.array([1.0, 1.0, 0.0])
    return flat / np.maximum(np.linalg.norm(flat, axis=-1, keepdims=True), 1e-12)


def _stands(legs: list[_Leg]) -> bool:
    """Whether the rig's rest pose stands: every paw well below its leg's root."""
    return all(leg.points[0, 2] - leg.points[3, 2] > 0.6 * leg.lengths.sum() for leg in legs)


def _pitch(angle: np.ndarray) -> np.ndarray:
    """Rotations (F, 3, 3) raising the +x axis by ``angle`` towards +z (about -y)."""
    c, s = np.cos(angle), np.sin(angle)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, z, -s], -1), np.stack([z, o, z], -1), np.stack([s, z, c], -1)], -2
    )


def _paw_goals(src, chains, body, leg_ratio, which: int) -> np.ndarray:
    """(F, 4, 3) the rig's goals for each leg chain's marker ``which`` (-1: paws, 1: the
    middle joints; NaN where a chain has no such marker)."""
    out = np.full((src.shape[0], 4, 3), np.nan)
    drop = np.array([0.0, 0.0, body["lift"]])
    for k, chain in enumerate(chains):
        if which > 0 and len(chain) < 4:
            continue
        point = src[:, chain[which]]
        source_root = 1.0 if LEGS[k] in FRONT else -1.0  # withers ahead, sacrum behind
        shift = body["root_offsets"][k] - leg_ratio * source_root * body["half_body"]
        out[:, k] = (
            body["centre"]
            - drop
            + leg_ratio * (point - body["source_centre"])
            + shift * body["forward"]
        )
    return out


def _directions(src, chains, segment: str) -> np.ndarray:
    """(F, 4, 3) unit directions of each leg chain's ``segment``: "middle" (elbow -> wrist, on
    chains of three segments) or "lower" (wrist -> paw, on chains of two or more); NaN where
    the chain has no such segment."""
    out = np.full((src.shape[0], 4, 3), np.nan)
    for k, chain in enumerate(chains):
        if segment == "middle" and len(chain) == 4:
            a, b = chain[1], chain[2]
        elif segment == "lower" and len(chain) >= 3:
            a, b = chain[-2], chain[-1]
        else:
            continue
        d = src[:, b] - src[:, a]
        out[:, k] = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    return out


def _part_directions(src, marker_set: MarkerSet) -> dict:
    """Neck, head, tail: the source segments' unit directions (F, 3), world space (the rig's
    groups aim along them whatever their rest pose, as the human retarget's bones do)."""
    segments = {}
    neck = marker_set.chains.get("neck")
    if neck is not None:
        segments["neck"] = (neck[0], neck[1])
        if len(neck) > 2:
            segments["head"] = (neck[-2], neck[-1])
    tail = marker_set.chains.get("tail")
    if tail is not None:
        segments["tail"] = (tail[0], tail[-1])
    out = {}
    for part, (a, b) in segments.items():
        d = src[:, marker_set.markers.index(b)] - src[:, marker_set.markers.index(a)]
        out[part] = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
    return out


def _reach_drop(legs, body, goals, lower, blend_frames: int) -> np.ndarray:
    """(F, 3) how far to lower the body so that the legs reach their paw goals.

    A rig whose legs are straighter than the source's (a horse after a dog) may not reach a
    paw goal a stride ahead from its standing height. The body goes down so that each wrist
    goal (the paw goal less the lower group along the source's lower segment) is within the
    upper and middle groups' reach, by at most a tenth of the leg; further, only as far as the
    paw goal needs (``_reachable_wrist`` then turns the lower group); the most over the legs,
    held and smoothed over a few frames.
    """
    rest_centre = np.mean([leg.points[0] for leg in legs], axis=0)
    need = np.zeros(len(goals))
    for k, leg in enumerate(legs):
        root = body["centre"] + (body["rotation"] @ (leg.points[0] - rest_centre)[:, None])[..., 0]
        up, middle, low = leg.lengths
        direction = np.where(np.isnan(lower[:, k]), [0.0, 0.0, -1.0], lower[:, k])
        wrist = _drop_to_reach(goals[:, k] - low * direction - root, 0.995 * (up + middle))
        paw = _drop_to_reach(goals[:, k] - root, 0.995 * (up + middle + low))
        need = np.maximum(need, np.maximum(np.minimum(wrist, 0.1 * (up + middle + low)), paw))
    width = 2 * blend_frames + 1
    padded = np.pad(need, blend_frames, mode="edge")
    held = np.lib.stride_tricks.sliding_window_view(padded, width).max(axis=1)
    padded = np.pad(held, blend_frames, mode="edge")
    smooth = np.lib.stride_tricks.sliding_window_view(padded, width).mean(axis=1)
    return smooth[:, None] * np.array([0.0, 0.0, 1.0])


def _drop_to_reach(w: np.ndarray, reach: float) -> np.ndarray:
    """(F,) the least drop of the root that brings a point ``w`` (F, 3) from the root within
    ``reach`` (0 if it is; the point's depth if nothing vertical will do)."""
    room = np.sqrt(np.maximum(reach**2 - np.sum(w[:, :2] ** 2, axis=1), 0.0))
    return np.clip(-w[:, 2] - room, 0.0, None)


def _root_shift(goals: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(F, 3) horizontal body offsets: the mean way of the planted paws to their pins,
    interpolated over frames without contact."""
    correction = np.zeros((len(goals), 2))
    for k in range(goals.shape[1]):
        offsets, _ = foot_lock.lock_offsets(goals[:, k], contacts[:, k], 0)
        correction += offsets[:, :2]
    planted = contacts.sum(axis=1)
    shift = np.zeros((len(goals), 3))
    held = planted > 0
    if held.any():
        t = np.arange(len(goals))
        mean = correction[held] / planted[held, None]
        for axis in range(2):
            shift[:, axis] = np.interp(t, t[held], mean[:, axis])
    return shift


def _locked(goals: np.ndarray, contacts: np.ndarray, blend_frames: int) -> np.ndarray:
    out = goals.copy()
    for k in range(goals.shape[1]):
        offsets, weights = foot_lock.lock_offsets(goals[:, k], contacts[:, k], blend_frames)
        out[:, k] = goals[:, k] + weights[:, None] * offsets
    return out


def _tail(rig: TargetRig, pose: np.ndarray, b: int) -> np.ndarray:
    return pose[:, b, :3, 3] + pose[:, b, :3, 1] * rig.lengths[b]


def _with_ancestors(rig: TargetRig, mapped: np.ndarray) -> np.ndarray:
    keyed = mapped.copy()
    for b in np.flatnonzero(mapped):
        p = rig.parents[b]
        while p >= 0 and not keyed[p]:
            keyed[p] = True
            p = rig.parents[p]
    return keyed


def _pose_rig(rig: TargetRig, bone_map: QuadrupedBoneMap, legs: list[_Leg], plan: _Plan):
    """Armature-space pose matrices (F, B, 4, 4): the hips on the body, each group's first
    bone turned (the legs by ``_leg_rotations``) and its other bones rigidly with it (whatever
    the rig's own hierarchy: a generated rig's FK toes hang from helper bones), every other
    bone carried by its parent."""
    n_frames = len(plan.centre)
    rest_rot, rest_head = rig.rest[:, :3, :3], rig.heads
    hips = rig.index(bone_map.hips)
    root = rig.index(bone_map.root) if bone_map.root else -1
    rest_centre = np.mean([leg.points[0] for leg in legs], axis=0)
    hips_head = plan.centre + (plan.body @ (rest_head[hips] - rest_centre)[:, None])[..., 0]
    parts, first_of = {}, {}
    for part in ("neck", "head", "tail"):
        bones = [rig.index(b) for b in bone_map.body.get(part, ())]
        if bones and part in plan.parts:
            parts[bones[0]] = (plan.parts[part], rig.tails[bones[-1]] - rest_head[bones[0]])
            first_of.update(dict.fromkeys(bones[1:], bones[0]))
    for leg in legs:
        for group in leg.bones:
            first_of.update(dict.fromkeys(group[1:], group[0]))
        first_of[leg.firsts[1]] = first_of[leg.firsts[2]] = leg.firsts[0]
    uppers = {leg.firsts[0]: k for k, leg in enumerate(legs)}
    turned: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    pose = np.zeros((n_frames, len(rig.names), 4, 4))
    pose[..., 3, 3] = 1.0
    for b in _order(rig.parents, first_of):
        p = rig.parents[b]
        if p < 0:
            carry = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
            head = np.broadcast_to(rest_head[b], (n_frames, 3)).copy()
        else:
            carry = pose[:, p, :3, :3] @ rest_rot[p].T
            head = pose[:, p, :3, 3] + carry @ (rest_head[b] - rest_head[p])
        delta = carry
        if b == hips:
            delta = plan.body
            if not rig.connected[b]:
                head = hips_head
        elif b == root:
            head = head + (plan.centre - rest_centre) * np.array([1.0, 1.0, 0.0])
        elif b in parts:
            direction, chord = parts[b]
            delta = rotation_between(carry @ chord, direction) @ carry
        elif b in uppers:
            k = uppers[b]
            delta, middle, lower, elbow, wrist = _leg_rotations(legs[k], k, head, carry, plan)
            turned[legs[k].firsts[1]] = (middle, elbow)
            turned[legs[k].firsts[2]] = (lower, wrist)
        elif b in turned:
            delta, head = turned[b]
        elif b in first_of:
            f = first_of[b]
            delta = pose[:, f, :3, :3] @ rest_rot[f].T
            head = pose[:, f, :3, 3] + delta @ (rest_head[b] - rest_head[f])
        pose[:, b, :3, :3] = delta @ rest_rot[b]
        pose[:, b, :3, 3] = head
    return pose


def _order(parents: np.ndarray, first_of: dict[int, int]) -> list[int]:
    """Bones after their parents and after the group bone they follow (``first_of``)."""
    deps = [{int(p)} - {-1} for p in parents]
    for b, f in first_of.items():
        deps[b].add(f)
    order, done = [], set()
    while len(order) < len(parents):
        ready = [b for b in range(len(parents)) if b not in done and deps[b] <= done]
        if not ready:
            raise InputError("expected leg and body groups that do not hang from each other")
        order += ready
        done.update(ready)
    return order


def _leg_rotations(leg: _Leg, k: int, root: np.ndarray, carry: np.ndarray, plan: _Plan):
    """Rest -> pose rotations (F, 3, 3) of a leg's upper, middle and lower groups, and the
    elbow (stifle) and wrist (hock) positions (F, 3) where the middle and lower groups start.

    The upper group aims at the mapped elbow (stifle) and the middle group along the source's
    middle segment, which gives the bend; the lower group's direction is the source's lower
    segment, so the wrist goal is the paw goal minus that segment; the two-bone IK of upper
    and middle reaches it, and the lower group then aims at the paw goal itself.
    """
    a0, m0, w0 = np.diff(leg.points, axis=0)  # rest chords upper, middle, lower
    goal = plan.goals[:, k]

    def fallback(want: np.ndarray, have: np.ndarray) -> np.ndarray:
        return np.where(np.isnan(want).any(axis=-1, keepdims=True), have, want)

    carried = carry @ a0
    upper = rotation_between(carried, fallback(plan.elbows[:, k] - root, carried)) @ carry
    elbow = root + upper @ a0
    middle_now = upper @ m0
    middle = rotation_between(middle_now, fallback(plan.middle[:, k], middle_now)) @ upper
    wrist = elbow + middle @ m0
    lower_now = middle @ w0
    lower_dir = fallback(plan.lower[:, k], lower_now)
    lower_dir = lower_dir / np.linalg.norm(lower_dir, axis=-1, keepdims=True)
    reach = 0.999 * np.linalg.norm([a0, m0], axis=1).sum()
    wrist_goal = _reachable_wrist(root, goal, np.linalg.norm(w0), lower_dir, reach)
    r_upper, r_middle = foot_lock.two_bone_ik(root, elbow, wrist, wrist_goal)
    upper = r_upper @ upper
    middle = r_middle @ r_upper @ middle
    elbow = root + upper @ a0
    wrist = elbow + middle @ m0
    lower = rotation_between(middle @ w0, goal - wrist) @ middle
    return upper, middle, lower, elbow, wrist


def _reachable_wrist(root, goal, length: float, direction, reach: float) -> np.ndarray:
    """Wrist goals (F, 3): ``length`` from the paw goals (F, 3) against ``direction`` (F, 3),
    the lower segment's wanted direction, or where that wrist would be farther than ``reach``
    from the leg's root (F, 3), the least turn of it towards the root that brings it within.
    """
    v0 = -direction
    to_root = root - goal
    v1 = to_root / np.maximum(np.linalg.norm(to_root, axis=-1, keepdims=True), 1e-12)
    angle = np.arccos(np.clip(np.sum(v0 * v1, axis=-1), -1.0, 1.0))[:, None]

    def towards_root(t: np.ndarray) -> np.ndarray:
        sin = np.maximum(np.sin(angle), 1e-9)
        v = (np.sin((1.0 - t) * angle) * v0 + np.sin(t * angle) * v1) / sin
        return np.where(angle > 1e-6, v, v0)

    def inside(t: np.ndarray) -> np.ndarray:
        return np.linalg.norm(goal + length * towards_root(t) - root, axis=-1) <= reach

    lo, hi = np.zeros((len(goal), 1)), np.ones((len(goal), 1))
    for _ in range(30):  # bisection: the wrist's distance to the root falls as t grows
        t = 0.5 * (lo + hi)
        ok = inside(t)[:, None]
        hi, lo = np.where(ok, t, hi), np.where(ok, lo, t)
    t = np.where(inside(np.zeros_like(lo))[:, None], 0.0, hi)
    return goal + length * towards_root(t)
