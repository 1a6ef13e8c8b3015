"""Structure selection (Sturm et al.): fit every model to every pair of parts, then a minimum spanning tree.

For K synchronized part tracks, every unordered pair (A, B) gets the relative track of B in A's frame
and all three joint models; the edge cost is −log p ≈ BIC/2 of the selected model. The minimum
spanning tree (networkx) over those costs is the kinematic graph, rooted at ``world`` or ``background`` when such a
part exists (``world`` is the vision pipeline's and ground truth's name for the static scene),
else at the first part. Axes and origins are reported in the frame of the input tracks at the
zero configuration (:func:`zero_poses`): every joint at the value it had the first frame its part
and parent were both seen.
"""

from __future__ import annotations

from itertools import combinations

import networkx as nx
import numpy as np

from kinograph.errors import InputError
from kinograph.kinematics import se3
from kinograph.kinematics.models import FitConfig, FitResult, Selection, fit_all, fit_model, thin_frames
from kinograph.types import Joint, KinematicGraph, PoseTrack


# names of the static scene part, the root of every graph when present
STATIC_NAMES = ("world", "background")


def _check_lengths(tracks: dict[str, PoseTrack]) -> None:
    if not isinstance(tracks, dict) or not all(isinstance(t, PoseTrack) for t in tracks.values()):
        raise InputError(f"expected a dict of part name -> kinograph.types.PoseTrack, got {type(tracks).__name__}")
    lengths = {name: len(t) for name, t in tracks.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k} has {v}" for k, v in lengths.items())
        raise InputError(f"part tracks must be synchronized (same number of poses): {desc}")


def fit_pairs(tracks: dict[str, PoseTrack], config: FitConfig = FitConfig()) -> dict[tuple[str, str], Selection]:
    """All models for every unordered pair, child relative to parent (parent first in ``tracks``
    order, except that a position-only track is the child of a full-pose one: its frame would be
    a translating frame, and the full-pose child's orientations in it would add likelihood terms no
    other edge of that part has, so the edge costs would not compare).

    Pairs seen together in fewer than 3 frames get no entry (no edge).
    """
    _check_lengths(tracks)
    frames = None
    if config.thin:  # one set of frames for every pair: comparable edge costs
        sp = config.sigma_pos if config.sigma_pos is not None else config.sigma_pos_floor
        sr = config.sigma_rot if config.sigma_rot is not None else config.sigma_rot_floor
        frames = thin_frames(list(tracks.values()), sp, sr)
    out: dict[tuple[str, str], Selection] = {}
    for a, b in combinations(tracks, 2):
        if tracks[a].orientations is None and tracks[b].orientations is not None:
            a, b = b, a
        rel = tracks[b].relative_to(tracks[a])
        if rel.n_valid < 3:
            continue
        out[(a, b)] = fit_all(rel, config, frames=frames)
    return out


def _pose_at(track: PoseTrack, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """(position, quaternion, frame) of ``track`` at the first frame ``valid`` holds (frame 0 if
    none); a position-only track's orientation is the identity."""
    idx = np.flatnonzero(valid & track.valid)
    i = int(idx[0]) if len(idx) else 0
    q = track.orientations[i] if track.orientations is not None else np.array([0.0, 0.0, 0.0, 1.0])
    return np.asarray(track.positions[i], float), np.asarray(q, float), i


def _to_frame(parent: PoseTrack, valid: np.ndarray, axis: np.ndarray, origin: np.ndarray):
    """Express a parent-local axis and origin in the tracks' frame at the first jointly valid frame."""
    return at_zero(_pose_at(parent, valid)[:2], axis, origin)


def zero_poses(edges: list[tuple[str, str]], tracks: dict[str, PoseTrack]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Pose (position, quaternion x,y,z,w; the tracks' frame) of every part's track frame at the
    zero configuration — the URDF's: every joint at the value it had the first frame its part and
    parent were both seen. ``edges``: (parent, child), parents before their children. A root sits
    at its pose the first frame it is seen; a child c of p at Z_p · P_p(f)⁻¹ · P_c(f), f that
    frame. Where the parent had moved by f (a handle first seen after its door opened), the child
    is carried back with it: its joint's axis at the zero is the door's hinge-relative one, not
    the one the opened door held."""
    zero: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for parent, child in edges:
        if parent not in zero:
            p, q, _ = _pose_at(tracks[parent], tracks[parent].valid)
            zero[parent] = (p, q)
        pp, qp, f = _pose_at(tracks[parent], tracks[child].valid)
        pc, qc, _ = _pose_at(tracks[child], tracks[parent].valid)
        ip, iq = se3.invert(pp, qp)
        rp, rq = se3.compose(ip, iq, pc, qc)  # the child in the parent's frame at f
        zero[child] = se3.compose(*zero[parent], rp, rq)
    return zero


def at_zero(zero_parent: tuple[np.ndarray, np.ndarray], axis: np.ndarray, origin: np.ndarray):
    """A parent-local axis and origin in the tracks' frame with the parent at its zero pose."""
    p0, q0 = zero_parent
    return se3.rotate(q0, axis), p0 + se3.rotate(q0, origin)


def undetermined_parents(graph: KinematicGraph, tracks: dict[str, PoseTrack], min_frames: int = 5,
                         max_move: float = 0.005, max_turn: float = np.radians(1.0)) -> list[tuple[str, str, str, int, int]]:
    """Joints whose parent the data cannot tell from another part: in every frame the child was
    tracked (with its parent), the parent and that other part did not move relative to each other
    (in 95 % of those frames the parent's pose relative to the other moves the child's reference
    point by at most ``max_move`` m from its median and turns by at most ``max_turn`` rad from
    the middle frame's — or by at most 4 σ of the tracks' frame-to-frame noise, when larger), so
    the child's motion is the same relative to either. A backrest seen
    only after the seat had swivelled reclines on the seat or on the world alike. (child, parent
    in the graph, the other, first and last such frame) per joint and other part; the child's
    own descendants are not candidates, and the other must be seen in 90 % of those frames."""
    below: dict[str, set[str]] = {p: set() for p in graph.parts}
    for j in reversed(graph.joints):  # parents before children: reversed, children are done first
        below[j.parent] |= {j.child} | below[j.child]
    out = []
    for j in graph.joints:
        c, p = j.child, j.parent
        seen = tracks[c].valid & tracks[p].valid
        for a in graph.parts:
            if a in (c, p) or a in below[c]:
                continue
            both = np.flatnonzero(seen & tracks[a].valid)
            if len(both) < min_frames or both.size < 0.9 * np.count_nonzero(seen):
                continue
            # the parent's motion relative to the other, at the child: where a point of the
            # parent's frame at the child's reference point goes in the other's frame
            rel = tracks[p].relative_to(tracks[a])
            at = np.asarray(tracks[c].relative_to(tracks[p]).positions, float)[both[len(both) // 2]]
            pos = np.asarray(rel.positions, float)[both]
            if rel.orientations is not None:
                q = np.asarray(rel.orientations, float)[both]
                pos = pos + se3.rotate(q, np.broadcast_to(at, pos.shape))
                turn = se3.quat_angle(q, np.broadcast_to(q[len(q) // 2], q.shape))
                if np.percentile(turn, 95) > max(max_turn, 4.0 * _white_noise(se3.quat_log(q))):
                    continue
            if np.percentile(np.linalg.norm(pos - np.median(pos, axis=0), axis=1), 95) > max(max_move, 4.0 * _white_noise(pos)):
                continue
            out.append((c, p, a, int(both[0]), int(both[-1])))
    return out


def _white_noise(x: np.ndarray) -> float:
    """The frame-to-frame noise σ of a signal (n, d) that rests, from its steps: 1.4826·MAD / √2
    per coordinate, combined (a slow, smooth motion has small steps: it is not taken for noise)."""
    if len(x) < 3:
        return 0.0
    d = np.diff(np.asarray(x, float), axis=0)
    return float(np.linalg.norm(1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0) / np.sqrt(2.0)))


def rooted_edges(T: nx.Graph, parts: list[str]) -> list[tuple[str, str]]:
    """The (parent, child) edges of a forest ``T`` over ``parts``: each tree rooted at the static
    scene (``world`` / ``background``) if it holds it, else at its first part; the static
    scene's tree first, breadth first."""
    root = next((p for p in STATIC_NAMES if p in parts), parts[0])
    out = []
    for comp in sorted(nx.connected_components(T), key=lambda c: root not in c):
        r = root if root in comp else min(comp, key=parts.index)
        out += list(nx.bfs_edges(T, r))
    return out


def spanning_tree(
    parts: list[str],
    edges: dict[tuple[str, str], tuple[FitResult, float, str]],
    tracks: dict[str, PoseTrack],
    frame: str = "input",
    *,
    scores: dict[tuple[str, str], tuple[dict[str, float], dict[str, float]]] | None = None,
    config: FitConfig = FitConfig(),
) -> KinematicGraph:
    """Minimum spanning tree over edge costs → a :class:`KinematicGraph`.

    ``edges[(parent, child)] = (chosen model fitted to child-in-parent, cost, evidence)``.
    ``scores[(parent, child)] = (bic by type, log-likelihood by type)`` is reported on each joint.
    A tree edge traversed against its stored direction is refitted (same type) the other way round.
    """
    G = nx.Graph()
    G.add_nodes_from(parts)
    for (a, b), (_, cost, _) in edges.items():
        G.add_edge(a, b, weight=float(cost))
    T = nx.minimum_spanning_tree(G, weight="weight")
    joints: list[Joint] = []
    order = rooted_edges(T, parts)
    zero = zero_poses(order, tracks)
    for parent, child in order:
        if (parent, child) in edges:
            res, _, evidence = edges[(parent, child)]
            key = (parent, child)
        else:
            res0, _, evidence = edges[(child, parent)]
            key = (child, parent)
            rel = tracks[child].relative_to(tracks[parent])
            res = fit_model(rel, res0.type, config)
        bic, ll = scores.get(key, ({}, {})) if scores else ({}, {})
        if not bic:
            bic, ll = {res.type: res.bic}, {res.type: res.log_likelihood}
        axis, origin = at_zero(zero[parent], res.axis, res.origin)
        params = {k: v for k, v in res.params.items() if not k.startswith("_")}
        params.update(
            axis_in_parent=res.axis,
            origin_in_parent=res.origin,
            k=res.k,
            n=res.n,
            outlier_ratio=res.outlier_ratio,
            pos_error=res.pos_error,
            rot_error=res.rot_error,
            sigma_pos=res.sigma_pos,
            sigma_rot=res.sigma_rot,
        )
        joints.append(
            Joint(parent, child, res.type, axis, origin, res.range, res.q, dict(bic), dict(ll), evidence, params)
        )
    return KinematicGraph(list(parts), joints, frame)


def select_structure(
    tracks: dict[str, PoseTrack], config: FitConfig = FitConfig(), frame: str = "input"
) -> KinematicGraph:
    """Vision-only structure selection: each pair's lowest-BIC model, cost BIC/2, minimum spanning tree."""
    _check_lengths(tracks)
    if len(tracks) < 2:
        raise InputError(f"structure selection needs at least 2 part tracks, got {len(tracks)}")
    sels = fit_pairs(tracks, config)
    edges = {k: (s.best, s.best.bic / 2.0, "vision") for k, s in sels.items()}
    scores = {
        k: ({t: m.bic for t, m in s.models.items()}, {t: m.log_likelihood for t, m in s.models.items()})
        for k, s in sels.items()
    }
    return spanning_tree(list(tracks), edges, tracks, frame, scores=scores, config=config)
