"""Structure selection over K synchronized part tracks."""

import numpy as np

from kinograph.kinematics import FitConfig, select_structure, se3
from kinograph.types import PoseTrack


def chain_tracks(n=240, seed=0, noise=0.003, rot_noise=0.01):
    """base (static, arbitrary pose) → lid (revolute about z of base) → slider (prismatic along lid x)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, n)
    theta = np.radians(70) * np.sin(np.pi * s) ** 2
    d = 0.25 * np.clip(2 * s - 0.5, 0, 1)
    qb = se3.matrix_to_quat(se3.random_rotation(rng))
    pb = np.array([0.2, -0.1, 1.2])
    base_p = np.tile(pb, (n, 1))
    base_q = np.tile(qb, (n, 1))
    # lid in base frame: rotation about the base z axis through (0.3, 0, 0), offset 0.4 m along x
    hinge = np.array([0.3, 0.0, 0.0])
    rz = se3.axis_angle_quat(np.tile([0.0, 0.0, 1.0], (n, 1)), theta)
    lid_local_p = hinge + se3.rotate(rz, np.tile([0.4, 0.0, 0.0], (n, 1)))
    lid_p, lid_q = se3.compose(base_p, base_q, lid_local_p, rz)
    # slider in lid frame: along lid's x axis
    sl_local = np.stack([d, np.zeros(n), np.full(n, 0.05)], axis=1)
    sl_p, sl_q = se3.compose(lid_p, lid_q, sl_local, np.tile([0, 0, 0, 1.0], (n, 1)))

    def noisy(p, q):
        pn = p + rng.normal(scale=noise, size=p.shape)
        qn = se3.quat_multiply(se3.rotvec_to_quat(rng.normal(scale=rot_noise, size=(n, 3))), q)
        return pn, qn

    tracks = {
        "background": PoseTrack(*noisy(base_p, base_q), name="background"),
        "lid": PoseTrack(*noisy(lid_p, lid_q), name="lid"),
        "slider": PoseTrack(*noisy(sl_p, sl_q), name="slider"),
    }
    truth = {
        ("background", "lid"): ("revolute", se3.rotate(qb, np.array([0.0, 0.0, 1.0]))),
        ("lid", "slider"): ("prismatic", se3.rotate(qb, np.array([1.0, 0.0, 0.0]))),  # at frame 0 lid x = base x
    }
    return tracks, truth


def test_three_part_chain():
    tracks, truth = chain_tracks()
    g = select_structure(tracks, FitConfig(sigma_pos=0.003, sigma_rot=0.01))
    assert g.parts == ["background", "lid", "slider"]
    got = {(j.parent, j.child): j for j in g.joints}
    assert set(got) == set(truth)
    for key, (type, axis) in truth.items():
        j = got[key]
        assert j.type == type
        # relative tracks compound two parts' noise (orientation noise × lever arm): 2° here
        assert abs(np.dot(j.axis, axis)) > np.cos(np.radians(2.0))
        assert set(j.bic) == {"rigid", "prismatic", "revolute"}
        assert j.bic[type] == min(j.bic.values())
    d = got[("lid", "slider")]
    assert abs(d.range[1] - 0.25) < 0.02
    r = got[("background", "lid")]
    assert abs(np.degrees(r.range[1]) - 70) < 3
    # hinge point in the world frame lies on the reported axis
    hinge_w = tracks["background"].positions[0] + se3.rotate(tracks["background"].orientations[0], [0.3, 0, 0])
    v = hinge_w - r.origin
    assert np.linalg.norm(v - np.dot(v, r.axis) * r.axis) < 0.02


def test_a_position_only_part_is_never_the_frame_of_a_full_pose_one():
    """A drawer known only by its positions beside a door with full poses: the door's orientations
    seen from the drawer's (translating) frame would give that edge likelihood terms no other edge
    of the drawer has, and the tree would hang the drawer off the door as a revolute joint."""
    rng = np.random.default_rng(1)
    n = 60
    ang = np.linspace(0, np.radians(70), n)
    q_door = se3.axis_angle_quat(np.tile([0.0, 0.0, 1.0], (n, 1)), ang)
    door_p = np.array([0.0, 0.0, 1.0]) + se3.rotate(q_door, np.tile([0.5, 0.0, 0.0], (n, 1)))
    tracks = {
        "background": PoseTrack(np.zeros((n, 3)) + rng.normal(scale=0.002, size=(n, 3)), np.tile([0, 0, 0, 1.0], (n, 1)),
                                name="background"),
        "drawer": PoseTrack(np.c_[np.linspace(0, 0.3, n), np.zeros(n), np.ones(n)] + rng.normal(scale=0.002, size=(n, 3)),
                            None, name="drawer"),
        "door": PoseTrack(door_p + rng.normal(scale=0.002, size=(n, 3)), q_door, name="door"),
    }
    for order in (["background", "drawer", "door"], ["background", "door", "drawer"]):
        g = select_structure({k: tracks[k] for k in order})
        got = {(j.parent, j.child): j.type for j in g.joints}
        assert got == {("background", "door"): "revolute", ("background", "drawer"): "prismatic"}, order


def test_graph_json_shape():
    tracks, _ = chain_tracks(n=120, seed=2)
    d = select_structure(tracks).to_dict()
    assert d["parts"] == ["background", "lid", "slider"]
    for j in d["joints"]:
        assert {"parent", "child", "type", "axis", "origin", "range"} <= set(j)
        assert len(j["q"]) == 120


def _chair(n=160, backrest_from=80, noise=0.0, seed=0):
    """An office chair: the seat swivels 60° (frames 10-50) about a vertical axis; the backrest,
    tracked from ``backrest_from`` on, reclines 20° on the seat (frames 100-140) about a
    horizontal hinge. Pipeline convention: reference points' paths, rotations since first seen."""
    t = np.arange(n)
    up, hinge_axis = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    centre, hinge = np.array([0.0, 0.3, 2.0]), np.array([0.0, 0.1, 2.2])
    Rs = se3.quat_to_matrix(se3.axis_angle_quat(up, np.radians(60) * np.clip((t - 10) / 40, 0, 1)))
    ts = centre - Rs @ centre
    Rh = se3.quat_to_matrix(se3.axis_angle_quat(hinge_axis, np.radians(20) * np.clip((t - 100) / 40, 0, 1)))
    Rb = Rs @ Rh
    tb = np.einsum("nij,nj->ni", Rs, hinge - Rh @ hinge) + ts

    rng = np.random.default_rng(seed)

    def track(R, tr, ref, first):
        valid = t >= first
        pos = np.einsum("nij,j->ni", R, ref) + tr + rng.normal(0, noise, (n, 3))
        q = se3.quat_multiply(se3.matrix_to_quat(R @ R[first].T), se3.rotvec_to_quat(rng.normal(0, 4 * noise, (n, 3))))
        return PoseTrack(pos, q, t / 30.0, valid)

    world = PoseTrack(np.zeros((n, 3)), np.tile([0.0, 0, 0, 1], (n, 1)), t / 30.0)
    return {"world": world, "seat": track(Rs, ts, centre + [0.1, 0.0, 0.0], 0),
            "backrest": track(Rb, tb, hinge + [0.0, -0.3, 0.05], backrest_from)}


def test_a_parent_the_data_cannot_tell_is_named():
    """The backrest, tracked only after the seat had swivelled, reclines on the seat or on the
    world alike (QA: learned on the world, with no word). Tracked from the start, the seat's
    swivel carries it: no doubt."""
    from kinograph.kinematics.structure import undetermined_parents

    tracks = _chair()
    graph = select_structure(tracks, FitConfig(sigma_pos=0.002, sigma_rot=0.01))
    ((child, parent, other, first, last),) = undetermined_parents(graph, tracks)
    assert child == "backrest" and {parent, other} == {"seat", "world"} and (first, last) == (80, 159)
    tracks = _chair(backrest_from=0)
    graph = select_structure(tracks, FitConfig(sigma_pos=0.002, sigma_rot=0.01))
    assert {(j.parent, j.child) for j in graph.joints} == {("world", "seat"), ("seat", "backrest")}
    assert undetermined_parents(graph, tracks) == []
    # noisy tracks (2 mm, 0.5° a frame): the seat's noise alone turns it 1° and moves the backrest's
    # point 7 mm at the 95th percentile (QA: the warning was missed) — still said
    tracks = _chair(noise=0.002)
    graph = select_structure(tracks, FitConfig())
    assert [(c, {p, o}) for c, p, o, *_ in undetermined_parents(graph, tracks)] == [("backrest", {"seat", "world"})]
    tracks = _chair(backrest_from=0, noise=0.002)
    assert undetermined_parents(select_structure(tracks, FitConfig()), tracks) == []


def test_structure_reports_its_warnings(tmp_path, cli):
    """``kinograph structure`` prints the coverage and parent warnings and writes them into
    graph.json (``coverage_warnings``) with ``input_units``, the unit of the track files."""
    import json

    files = []
    for name, tr in _chair().items():
        rows = [[float(v) for v in p] + [float(v) for v in q] if ok else [None] * 7
                for p, q, ok in zip(tr.positions, tr.orientations, tr.valid)]
        (tmp_path / f"{name}.json").write_text(json.dumps({"positions": [r[:3] for r in rows],
                                                          "orientations": [r[3:] for r in rows]}))
        files.append(str(tmp_path / f"{name}.json"))
    code, out, err = cli(["structure", *files, "--out", str(tmp_path / "out")])
    assert code == 0, err
    text = " ".join(out.split())  # (the console wraps long lines)
    assert "tracked (frames 80-159) only while" in text and "known in 80 of 160 frames" in text
    g = json.loads((tmp_path / "out" / "graph.json").read_text())
    assert g["input_units"] == "m" and any("the data cannot tell" in w for w in g["coverage_warnings"])
    code, out, err = cli(["structure", *files, "--json"])
    assert code == 0 and any("the data cannot tell" in w for w in json.loads(out)["coverage_warnings"])
