"""Replay per-frame joint values through an exported URDF in MuJoCo and measure how well the model
reproduces the observed part poses (the URDF round trip)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from kinograph.export.urdf import _name, link_frames
from kinograph.kinematics import se3
from kinograph.types import KinematicGraph, PoseTrack


def replay_error(urdf_path: str | Path, graph: KinematicGraph, tracks: dict[str, PoseTrack]):
    """Median / max position error (m) and median orientation error (rad) over all parts and frames.

    Each part's observed motion relative to its first frame, P(t)·P(0)⁻¹, is compared with the URDF's
    forward kinematics at the joint values q(t) of the graph (frames where a q is unknown are skipped).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(urdf_path))
    data = mujoco.MjData(model)
    frames = link_frames(graph)
    n = len(next(iter(tracks.values())))
    qadr = []
    for j in graph.joints:
        if j.type == "rigid":
            continue
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, _name(j.parent) + "__" + _name(j.child))
        qadr.append((j, model.jnt_qposadr[jid]))
    pos_err, rot_err = [], []
    for t in range(n):
        data.qpos[:] = 0
        ok = True
        for j, adr in qadr:
            if not np.isfinite(j.q[t]):
                ok = False
                break
            data.qpos[adr] = j.q[t]
        if not ok:
            continue
        mujoco.mj_kinematics(model, data)
        for part, tr in tracks.items():
            if tr.orientations is None or not (tr.valid[t] and tr.valid[0]):
                continue
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, _name(part))
            lp = data.xpos[bid].copy()
            lq = se3.canonical_quat(np.roll(data.xquat[bid], -1))  # MuJoCo (w,x,y,z) → (x,y,z,w)
            # predicted motion M = Link(t) · Trans(−L0); predicted pose = M · P(0)
            mp, mq = se3.compose(lp, lq, -frames[part], np.array([0, 0, 0, 1.0]))
            pp, pq = se3.compose(mp, mq, tr.positions[0], tr.orientations[0])
            pos_err.append(float(np.linalg.norm(pp - tr.positions[t])))
            rot_err.append(float(se3.quat_angle(pq, tr.orientations[t])))
    if not pos_err:
        return float("nan"), float("nan"), float("nan")
    return float(np.median(pos_err)), float(np.max(pos_err)), float(np.median(rot_err))
