"""Structure selection (Sturm et al.): fit every model to every pair of parts, then a minimum spanning tree.

For K synchronized part tracks, every unordered pair (A, B) gets the relative track of B in A's frame
and all three joint models; the edge cost is −log p ≈ BIC/2 of the selected model. The minimum
spanning tree (networkx) over those costs is the kinematic graph, rooted at ``world`` or ``background`` when such a
part exists (``world`` is the vision pipeline's and ground truth's name for the static scene),
else at the first part. Axes and origins are reported in the frame of the input tracks,
using the parent's pose at the first frame where both parts are seen.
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


def _to_frame(parent: PoseTrack, valid: np.ndarray, axis: np.ndarray, origin: np.ndarray):
    """Express a parent-local axis and origin in the tracks' frame at the first jointly valid frame."""
    idx = np.flatnonzero(valid & parent.valid)
    i = int(idx[0]) if len(idx) else 0
    p0 = parent.positions[i]
    if parent.orientations is None:
        return axis.copy(), origin + p0
    q0 = parent.orientations[i]
    return se3.rotate(q0, axis), p0 + se3.rotate(q0, origin)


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
    for parent, child in rooted_edges(T, parts):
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
        valid = tracks[parent].valid & tracks[child].valid
        axis, origin = _to_frame(tracks[parent], valid, res.axis, res.origin)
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
