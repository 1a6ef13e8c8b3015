"""Built-in articulated objects mirroring the paper's eight, procedurally varied by seed.

Each builder returns an :class:`~kinograph.sim.scene.ObjectModel`: MJCF of the object (world z up,
front facing -y, floor at z = 0), its tagged parts, tag placements, hand grip sites, the motion
program and the caption variant. Parts with their N* (Table I): door 1, chair 1, refrigerator 1,
microwave 1, drawer 2, monitor 3, bicycle 3, office_chair 2.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from kinograph.sim.motion import Action
from kinograph.sim.scene import ObjectModel, TagSpec

# tag rotations in a body frame: columns = tag x, y, z (z = outward normal)
FACE_FRONT = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # normal -y, tag up = +z, right = +x
FACE_TOP = np.eye(3)                                             # normal +z, up = +y


def _face(normal, up) -> np.ndarray:
    z = np.asarray(normal, float)
    y = np.asarray(up, float)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def _f(*v: float) -> str:
    return " ".join(f"{x:.5f}" for x in v)


def _box(pos, size, mat, name="", extra="") -> str:
    n = f' name="{name}"' if name else ""
    return f'<geom{n} type="box" pos="{_f(*pos)}" size="{_f(*size)}" material="{mat}" {extra}/>'


def _doc(name: str, materials: list[str], body: str) -> str:
    mats = "".join(f'<material name="{m}"/>' for m in materials)
    return (f'<mujoco model="{name}"><compiler angle="radian"/>'
            f'<default><geom contype="0" conaffinity="0"/></default>'
            f"<asset>{mats}</asset><worldbody>{body}</worldbody></mujoco>")


def _spec(xml: str):
    import mujoco

    return mujoco.MjSpec.from_string(xml)


def _colour(rng, lo, hi) -> tuple[float, float, float]:
    return tuple(float(x) for x in rng.uniform(lo, hi))


def _wood(rng) -> tuple[float, float, float]:
    return _colour(rng, [0.45, 0.28, 0.14], [0.8, 0.55, 0.32])


def _painted(rng) -> tuple[float, float, float]:
    return _colour(rng, [0.35, 0.35, 0.35], [0.95, 0.95, 0.95])


def _variant(rng, options=("open", "close", "open_close"), p=(0.45, 0.2, 0.35)) -> str:
    return str(options[int(rng.choice(len(options), p=np.asarray(p) / np.sum(p)))])


def _swing(variant: str, lo: float, hi: float) -> list[tuple[float, float]]:
    """Joint (from, to) pairs for a caption variant."""
    if variant == "open":
        return [(lo, hi)]
    if variant == "close":
        return [(hi, lo)]
    return [(lo, hi), (hi, lo)]


# -------------------------------------------------------------------------------------------
def door(rng: np.random.Generator) -> ObjectModel:
    """A hinged door in a wall, opening towards the camera (N* = 1)."""
    w = rng.uniform(0.78, 0.95)
    h = rng.uniform(1.95, 2.1)
    t = 0.04
    ang = math.radians(rng.uniform(58, 82))
    left = rng.random() < 0.5  # hinge side
    x0 = -w / 2 if left else w / 2
    sgn = 1.0 if left else -1.0
    wall = "".join([
        _box((-(w / 2 + 0.05 + 0.6), 0.05, 1.2), (0.6, 0.05, 1.2), "wall"),
        _box(((w / 2 + 0.05 + 0.6), 0.05, 1.2), (0.6, 0.05, 1.2), "wall"),
        _box((0, 0.05, (h + 0.06 + 2.4) / 2), (w / 2 + 0.05, 0.05, (2.4 - h - 0.06) / 2), "wall"),
        _box((-(w / 2 + 0.025), 0.0, (h + 0.05) / 2), (0.025, 0.06, (h + 0.05) / 2), "trim"),
        _box(((w / 2 + 0.025), 0.0, (h + 0.05) / 2), (0.025, 0.06, (h + 0.05) / 2), "trim"),
        _box((0, 0.0, h + 0.03), (w / 2 + 0.05, 0.06, 0.025), "trim"),
        '<geom type="box" pos="0 0.9 1.2" size="0.6 0.02 1.2" material="hall"/>',
    ])
    hx = sgn * (w - 0.09)
    hz = rng.uniform(0.95, 1.05)
    # the door body frame sits on the hinge line; the panel extends along +x (left hinge) or -x
    body = (
        f'<body name="door" pos="{_f(x0, 0, 0)}">'
        f'<joint name="door_hinge" type="hinge" axis="0 0 {-sgn:.0f}" range="0 {math.radians(100):.4f}"/>'
        + _box((sgn * w / 2, 0, h / 2), (w / 2 - 0.003, t / 2, h / 2 - 0.003), "panel")
        + _box((sgn * w / 2, -t / 2 - 0.001, h * 0.72), (w * 0.36, 0.002, h * 0.18), "panel_inset")
        + f'<geom type="capsule" fromto="{_f(hx, -t / 2, hz, hx, -t / 2 - 0.06, hz)}" size="0.012" material="handle"/>'
        + f'<geom type="capsule" fromto="{_f(hx, -t / 2 - 0.06, hz, hx - sgn * 0.12, -t / 2 - 0.06, hz)}" size="0.011" material="handle"/>'
        + f'<site name="door_grip" pos="{_f(hx - sgn * 0.06, -t / 2 - 0.07, hz)}" size="0.01"/>'
        + "</body>"
    )
    mats = ["wall", "trim", "hall", "panel", "panel_inset", "handle"]
    xml = _doc("door", mats, wall + body)
    variant = _variant(rng)
    tag = TagSpec("door", np.array([sgn * w * 0.55, -t / 2 - 0.002, h * 0.5]), FACE_FRONT, 0.16)
    acts = [Action({"door_hinge": s}, "door_grip", {"door_hinge": "revolute"}) for s in _swing(variant, 0.0, ang)]
    return ObjectModel(
        name="door", spec=_spec(xml), parts=["door"], joints={"door": "door_hinge"}, parents={"door": "world"},
        tags=[tag], actions=acts, initial={"door_hinge": acts[0].targets["door_hinge"][0]},
        materials={"wall": ("wallpaper", _painted(rng)), "trim": ("painted", _painted(rng)),
                   "hall": ("painted", _colour(rng, [0.2] * 3, [0.5] * 3)),
                   "panel": ("wood", _wood(rng)), "panel_inset": ("wood", _wood(rng)), "handle": ("metal", (0.7, 0.7, 0.72))},
        nouns={"door": "door"}, variant=variant, azimuth_range=(22, 40) if left else (-40, -22),  # see the open panel
        elevation_range=(5, 18), focus=np.array([0.0, -0.35, 1.05]), framing=1.0,
    )


# -------------------------------------------------------------------------------------------
def drawer(rng: np.random.Generator) -> ObjectModel:
    """A static cabinet with two drawers, each pulled out (N* = 2)."""
    W = rng.uniform(0.5, 0.75)
    D = rng.uniform(0.4, 0.5)
    H = rng.uniform(0.65, 0.85)
    wall = 0.018
    dh = (H - 3 * wall) / 2
    body = [
        _box((0, 0, H - wall / 2), (W / 2, D / 2, wall / 2), "carcass"),
        _box((0, 0, wall / 2), (W / 2, D / 2, wall / 2), "carcass"),
        _box((-W / 2 + wall / 2, 0, H / 2), (wall / 2, D / 2, H / 2), "carcass"),
        _box((W / 2 - wall / 2, 0, H / 2), (wall / 2, D / 2, H / 2), "carcass"),
        _box((0, D / 2 - wall / 2, H / 2), (W / 2, wall / 2, H / 2), "carcass"),
        _box((0, 0, H / 2), (W / 2 - wall, D / 2 - wall, wall / 2), "carcass"),
    ]
    travel = [rng.uniform(0.2, 0.3), rng.uniform(0.2, 0.3)]
    names = ["top_drawer", "bottom_drawer"]
    tags: list[TagSpec] = []
    for k, name in enumerate(names):
        zc = H - wall - dh / 2 - k * (dh + wall)
        fw, fh = W / 2 - 0.004, dh / 2 - 0.004
        dd = D - 2 * wall - 0.02
        bw = W / 2 - wall - 0.005
        inner = (
            _box((0, -D / 2 + 0.01, 0), (fw, 0.01, fh), f"front{k}")
            + _box((0, -D / 2 + 0.02 + dd / 2, -fh + 0.006), (bw, dd / 2, 0.006), "box_inner")
            + _box((-bw + 0.006, -D / 2 + 0.02 + dd / 2, -0.01), (0.006, dd / 2, fh - 0.03), "box_inner")
            + _box((bw - 0.006, -D / 2 + 0.02 + dd / 2, -0.01), (0.006, dd / 2, fh - 0.03), "box_inner")
            + _box((0, -D / 2 + 0.02 + dd - 0.006, -0.01), (bw, 0.006, fh - 0.03), "box_inner")
            + f'<geom type="capsule" fromto="{_f(-0.07, -D / 2 - 0.035, fh * 0.35, 0.07, -D / 2 - 0.035, fh * 0.35)}" size="0.01" material="knob"/>'
            + f'<geom type="capsule" fromto="{_f(-0.07, -D / 2 - 0.035, fh * 0.35, -0.07, -D / 2, fh * 0.35)}" size="0.008" material="knob"/>'
            + f'<geom type="capsule" fromto="{_f(0.07, -D / 2 - 0.035, fh * 0.35, 0.07, -D / 2, fh * 0.35)}" size="0.008" material="knob"/>'
            + f'<site name="{name}_grip" pos="{_f(0, -D / 2 - 0.045, fh * 0.35)}" size="0.01"/>'
        )
        body.append(
            f'<body name="{name}" pos="{_f(0, 0, zc)}">'
            f'<joint name="{name}_slide" type="slide" axis="0 -1 0" range="0 {D * 0.8:.4f}"/>{inner}</body>'
        )
        ts = min(0.09, 1.6 * fh * 0.45)
        tx = -fw * 0.55 if rng.random() < 0.5 else fw * 0.55
        tags.append(TagSpec(name, np.array([tx, -D / 2, -fh * 0.15]), FACE_FRONT, ts))
    xml = _doc("drawer", ["carcass", "front0", "front1", "box_inner", "knob"], "".join(body))
    variant = _variant(rng, ("open", "open_close"), (0.5, 0.5))
    order = [0, 1] if rng.random() < 0.5 else [1, 0]
    acts: list[Action] = []
    for k in order:
        n = names[k]
        for s in _swing(variant, 0.0, travel[k]):
            acts.append(Action({f"{n}_slide": s}, f"{n}_grip", {f"{n}_slide": "prismatic"}))
    wood = _wood(rng)
    return ObjectModel(
        name="drawer", spec=_spec(xml), parts=names, joints={n: f"{n}_slide" for n in names},
        parents={n: "world" for n in names}, tags=tags, actions=acts,
        initial={f"{n}_slide": 0.0 for n in names},
        materials={"carcass": ("wood", wood), "front0": ("painted", _painted(rng)), "front1": ("painted", _painted(rng)),
                   "box_inner": ("wood", _wood(rng)), "knob": ("metal", (0.65, 0.65, 0.68))},
        nouns={"top_drawer": "top drawer", "bottom_drawer": "bottom drawer"}, variant=variant,
        caption_vars={"first": ["top drawer", "bottom drawer"][order[0]], "second": ["top drawer", "bottom drawer"][order[1]]},
        azimuth_range=(-30, 30), elevation_range=(20, 38), framing=1.05,
    )


def _cap(p0, p1, r, mat, extra="") -> str:
    return f'<geom type="capsule" fromto="{_f(*p0, *p1)}" size="{r:.5f}" material="{mat}" {extra}/>'


def _cyl(p0, p1, r, mat) -> str:
    return f'<geom type="cylinder" fromto="{_f(*p0, *p1)}" size="{r:.5f}" material="{mat}"/>'


def _push_pull(rng) -> str:
    return "push" if rng.random() < 0.5 else "pull"


# -------------------------------------------------------------------------------------------
def chair(rng: np.random.Generator) -> ObjectModel:
    """A wooden chair pushed away or pulled towards the person across the floor (N* = 1)."""
    w = rng.uniform(0.4, 0.48)
    sh = rng.uniform(0.43, 0.48)
    bh = rng.uniform(0.38, 0.48)
    leg = 0.02
    travel = rng.uniform(0.3, 0.45)
    g = [
        _box((0, 0, sh), (w / 2, w / 2, 0.02), "seat"),
        *[_box((sx * (w / 2 - leg), sy * (w / 2 - leg), sh / 2), (leg, leg, sh / 2), "legs")
          for sx in (-1, 1) for sy in (-1, 1)],
        *[_box((sx * (w / 2 - leg), w / 2 - leg, sh + bh / 2), (leg, leg, bh / 2), "legs") for sx in (-1, 1)],
        _box((0, w / 2 - leg, sh + bh - 0.05), (w / 2 - 2 * leg, 0.012, 0.06), "back"),
        _box((0, w / 2 - leg, sh + bh * 0.45), (w / 2 - 2 * leg, 0.01, 0.04), "back"),
        *[_box((0, sy * (w / 2 - leg), 0.12), (w / 2 - 2 * leg, 0.01, 0.012), "legs") for sy in (-1, 1)],
        f'<site name="chair_grip" pos="{_f(0.06, w / 2 - leg - 0.02, sh + bh + 0.01)}" size="0.01"/>',
    ]
    variant = _push_pull(rng)
    axis = "0 1 0"  # away from the person (camera side is -y)
    se = (0.0, travel) if variant == "push" else (travel, 0.0)
    start = -0.5 * travel
    body = f'<body name="chair" pos="{_f(0, start, 0)}"><joint name="chair_slide" type="slide" axis="{axis}" range="0 1"/>' + "".join(g) + "</body>"
    xml = _doc("chair", ["seat", "legs", "back"], body)
    tag = TagSpec("chair", np.array([0.0, w / 2 - leg - 0.012, sh + bh - 0.05]), FACE_FRONT, 0.09)
    wood = _wood(rng)
    return ObjectModel(
        name="chair", spec=_spec(xml), parts=["chair"], joints={"chair": "chair_slide"}, parents={"chair": "world"},
        tags=[tag], actions=[Action({"chair_slide": se}, "chair_grip", {"chair_slide": "prismatic"})],
        initial={"chair_slide": se[0]},
        materials={"seat": ("fabric" if rng.random() < 0.5 else "wood", _colour(rng, [0.2] * 3, [0.8] * 3)),
                   "legs": ("wood", wood), "back": ("wood", wood)},
        nouns={"chair": "chair"}, variant=variant, azimuth_range=(-35, 35), elevation_range=(20, 35), framing=1.1,
    )


# -------------------------------------------------------------------------------------------
def refrigerator(rng: np.random.Generator) -> ObjectModel:
    """A fridge whose main door swings open towards the camera (N* = 1); the freezer door stays."""
    W = rng.uniform(0.6, 0.75)
    D = rng.uniform(0.6, 0.7)
    H = rng.uniform(1.6, 1.85)
    fz = H * rng.uniform(0.28, 0.34)   # freezer height (top)
    t = 0.05
    ang = math.radians(rng.uniform(65, 90))
    left = rng.random() < 0.5
    sgn = 1.0 if left else -1.0
    x0 = -sgn * W / 2
    hdoor = H - fz - 0.02
    carcass = (
        _box((0, 0, H / 2), (W / 2, D / 2, H / 2), "fridge_body")
        + _box((0, -D / 2 - t / 2, H - fz / 2), (W / 2 - 0.004, t / 2, fz / 2 - 0.006), "freezer_door")
        + _cap((-sgn * (W / 2 - 0.07), -D / 2 - t - 0.035, H - fz + 0.06), (-sgn * (W / 2 - 0.07), -D / 2 - t - 0.035, H - 0.08), 0.012, "handle")
    )
    hx = sgn * (W - 0.07)
    door = (
        f'<body name="fridge_door" pos="{_f(x0, -D / 2 - t / 2, 0.0)}">'
        f'<joint name="fridge_hinge" type="hinge" axis="0 0 {-sgn:.0f}" range="0 {math.radians(110):.4f}"/>'
        + _box((sgn * W / 2, 0, 0.01 + hdoor / 2), (W / 2 - 0.004, t / 2, hdoor / 2 - 0.006), "fridge_door")
        + _cap((hx, -t / 2 - 0.035, 0.35 * hdoor), (hx, -t / 2 - 0.035, 0.85 * hdoor), 0.012, "handle")
        + _cap((hx, -t / 2 - 0.035, 0.4 * hdoor), (hx, -t / 2, 0.4 * hdoor), 0.01, "handle")
        + _cap((hx, -t / 2 - 0.035, 0.8 * hdoor), (hx, -t / 2, 0.8 * hdoor), 0.01, "handle")
        + f'<site name="fridge_grip" pos="{_f(hx, -t / 2 - 0.05, 0.62 * hdoor)}" size="0.01"/>'
        + "</body>"
    )
    xml = _doc("refrigerator", ["fridge_body", "freezer_door", "fridge_door", "handle"], carcass + door)
    variant = _variant(rng)
    col = _colour(rng, [0.75] * 3, [0.97] * 3)
    tag = TagSpec("fridge_door", np.array([sgn * W * 0.45, -t / 2, 0.62 * hdoor]), FACE_FRONT, 0.13)
    acts = [Action({"fridge_hinge": s_}, "fridge_grip", {"fridge_hinge": "revolute"}) for s_ in _swing(variant, 0.0, ang)]
    return ObjectModel(
        name="refrigerator", spec=_spec(xml), parts=["fridge_door"], joints={"fridge_door": "fridge_hinge"},
        parents={"fridge_door": "world"}, tags=[tag], actions=acts, initial={"fridge_hinge": acts[0].targets["fridge_hinge"][0]},
        materials={"fridge_body": ("metal", col), "freezer_door": ("painted", col), "fridge_door": ("painted", col),
                   "handle": ("metal", (0.6, 0.6, 0.62))},
        nouns={"fridge_door": "refrigerator door"}, variant=variant, elevation_range=(8, 22), framing=1.0,
        azimuth_range=(18, 35) if left else (-35, -18),
        focus=np.array([0.0, -D / 2 - 0.3, 0.55 * H]),
    )


# -------------------------------------------------------------------------------------------
def _table(w, d, h, mat) -> str:
    return _box((0, 0, h - 0.015), (w / 2, d / 2, 0.015), mat) + "".join(
        _box((sx * (w / 2 - 0.04), sy * (d / 2 - 0.04), (h - 0.03) / 2), (0.02, 0.02, (h - 0.03) / 2), mat)
        for sx in (-1, 1) for sy in (-1, 1))


def microwave(rng: np.random.Generator) -> ObjectModel:
    """A microwave on a table; its door is hinged on the left (N* = 1)."""
    W = rng.uniform(0.45, 0.55)
    D = rng.uniform(0.35, 0.42)
    H = rng.uniform(0.27, 0.33)
    th = rng.uniform(0.72, 0.78)
    panel = 0.12
    dw = W - panel
    t = 0.03
    ang = math.radians(rng.uniform(75, 100))
    body = (
        _table(1.0, 0.6, th, "table")
        + _box((0, 0.05, th + H / 2), (W / 2, D / 2, H / 2), "mw_body")
        + _box((W / 2 - panel / 2, 0.05 - D / 2 - 0.003, th + H / 2), (panel / 2 - 0.004, 0.003, H / 2 - 0.01), "mw_panel")
    )
    y0 = 0.05 - D / 2 - t / 2
    door = (
        f'<body name="mw_door" pos="{_f(-W / 2, y0, th)}">'
        f'<joint name="mw_hinge" type="hinge" axis="0 0 -1" range="0 {math.radians(120):.4f}"/>'
        + _box((dw / 2, 0, H / 2), (dw / 2 - 0.003, t / 2, H / 2 - 0.004), "mw_door")
        + _box((dw * 0.45, -t / 2 - 0.001, H / 2), (dw * 0.32, 0.001, H * 0.3), "mw_window")
        + _cap((dw - 0.03, -t / 2 - 0.03, H * 0.2), (dw - 0.03, -t / 2 - 0.03, H * 0.8), 0.01, "mw_panel")
        + _cap((dw - 0.03, -t / 2 - 0.03, H * 0.25), (dw - 0.03, -t / 2, H * 0.25), 0.008, "mw_panel")
        + _cap((dw - 0.03, -t / 2 - 0.03, H * 0.75), (dw - 0.03, -t / 2, H * 0.75), 0.008, "mw_panel")
        + f'<site name="mw_grip" pos="{_f(dw - 0.03, -t / 2 - 0.045, H * 0.5)}" size="0.01"/>'
        + "</body>"
    )
    xml = _doc("microwave", ["table", "mw_body", "mw_panel", "mw_door", "mw_window"], body + door)
    variant = _variant(rng)
    tag = TagSpec("mw_door", np.array([dw * 0.82, -t / 2, H * 0.72]), FACE_FRONT, min(0.06, H * 0.22))
    acts = [Action({"mw_hinge": s_}, "mw_grip", {"mw_hinge": "revolute"}) for s_ in _swing(variant, 0.0, ang)]
    col = _colour(rng, [0.1] * 3, [0.9] * 3)
    return ObjectModel(
        name="microwave", spec=_spec(xml), parts=["mw_door"], joints={"mw_door": "mw_hinge"}, parents={"mw_door": "world"},
        tags=[tag], actions=acts, initial={"mw_hinge": acts[0].targets["mw_hinge"][0]},
        materials={"table": ("wood", _wood(rng)), "mw_body": ("metal", col), "mw_panel": ("plastic", _painted(rng)),
                   "mw_door": ("painted", col), "mw_window": ("dark_plastic", (0.05, 0.05, 0.05))},
        nouns={"mw_door": "microwave door"}, variant=variant, azimuth_range=(8, 32), elevation_range=(18, 32),
        framing=1.15,
    )


# -------------------------------------------------------------------------------------------
def monitor(rng: np.random.Generator) -> ObjectModel:
    """A monitor on a desk: the base swivels, the neck slides up, the screen tilts (N* = 3)."""
    th = rng.uniform(0.72, 0.76)
    sw = rng.uniform(0.5, 0.62)
    sh = sw * rng.uniform(0.56, 0.62)
    st = 0.03
    nh = rng.uniform(0.22, 0.28)
    swivel = math.radians(rng.uniform(25, 40)) * (1 if rng.random() < 0.5 else -1)
    lift = rng.uniform(0.08, 0.12)
    tilt = math.radians(rng.uniform(15, 25))
    display_on = rng.random() < 0.5
    scr = (
        _box((0, -st / 2 - 0.001, 0), (sw / 2, 0.001, sh / 2), "display")
        + _box((0, 0, 0), (sw / 2 + 0.012, st / 2, sh / 2 + 0.012), "bezel")
        + _box((0, st / 2 + 0.02, 0), (0.08, 0.02, 0.08), "bezel")
        + f'<site name="screen_grip_top" pos="{_f(sw * 0.3, -st / 2 - 0.02, sh / 2 + 0.015)}" size="0.01"/>'
        + f'<site name="screen_grip_side" pos="{_f(sw / 2 + 0.03, -0.02, -sh * 0.1)}" size="0.01"/>'
    )
    neck = (
        _box((0, 0, 0.0), (0.03, 0.015, nh / 2), "neck")
        + f'<body name="screen" pos="{_f(0, -0.055, nh / 2 - 0.02)}">'
        f'<joint name="screen_tilt" type="hinge" axis="1 0 0" range="-0.3 0.6"/>{scr}</body>'
    )
    base = (
        _cyl((0, 0, 0), (0, 0, 0.015), 0.13, "base")
        + _box((0, 0.03, 0.07), (0.04, 0.02, 0.06), "base")
        + f'<body name="neck" pos="{_f(0, 0.0, 0.015 + nh / 2 + 0.02)}">'
        f'<joint name="neck_lift" type="slide" axis="0 0 1" range="0 0.15"/>{neck}</body>'
    )
    body = _table(1.2, 0.7, th, "desk") + f'<body name="base" pos="{_f(0, 0.05, th)}"><joint name="base_swivel" type="hinge" axis="0 0 1" range="-1 1"/>{base}</body>'
    xml = _doc("monitor", ["desk", "base", "neck", "bezel", "display"], body)
    tags = [
        TagSpec("base", np.array([0.0, -0.07, 0.015]), FACE_TOP, 0.07),
        TagSpec("neck", np.array([0.0, -0.015, -nh / 2 + 0.03]), FACE_FRONT, 0.045),
        TagSpec("screen", np.array([-sw / 2 + 0.06, -st / 2 - 0.002, -sh / 2 + 0.06]), FACE_FRONT, 0.08),
    ]
    order = list(rng.permutation(3))
    program = {0: Action({"base_swivel": (0.0, swivel)}, "screen_grip_side", {"base_swivel": "revolute"}),
               1: Action({"neck_lift": (0.0, lift)}, "screen_grip_top", {"neck_lift": "prismatic"}),
               2: Action({"screen_tilt": (0.0, tilt)}, "screen_grip_top", {"screen_tilt": "revolute"})}
    acts = [program[int(k)] for k in order]
    names = ["base", "neck", "screen"]
    return ObjectModel(
        name="monitor", spec=_spec(xml), parts=names, joints={"base": "base_swivel", "neck": "neck_lift", "screen": "screen_tilt"},
        parents={"base": "world", "neck": "base", "screen": "neck"}, tags=tags, actions=acts,
        initial={"base_swivel": 0.0, "neck_lift": 0.0, "screen_tilt": 0.0},
        materials={"desk": ("wood", _wood(rng)), "base": ("dark_plastic", (0.05, 0.05, 0.06)),
                   "neck": ("dark_plastic", (0.06, 0.06, 0.06)), "bezel": ("dark_plastic", (0.04, 0.04, 0.05)),
                   "display": ("poster", (1, 1, 1)) if display_on else ("dark_plastic", (0.02, 0.02, 0.03))},
        nouns={"base": "base", "neck": "neck", "screen": "screen"}, variant="adjust",
        caption_vars={"order": ",".join(names[int(k)] for k in order)},
        azimuth_range=(-30, 30), elevation_range=(15, 30), framing=1.25,
        focus=np.array([0.0, 0.0, th + 0.3]),
    )


# -------------------------------------------------------------------------------------------
def _wheel(name: str, r: float, tire: float, mat_tire: str, mat_spoke: str, mat_hub: str) -> str:
    g = []
    n = 18
    for k in range(n):
        a0, a1 = 2 * math.pi * k / n, 2 * math.pi * (k + 1) / n
        g.append(_cap((r * math.cos(a0), 0, r * math.sin(a0)), (r * math.cos(a1), 0, r * math.sin(a1)), tire, mat_tire))
    for k in range(12):
        a = 2 * math.pi * k / 12
        g.append(_cap((0.04 * math.cos(a), (-1) ** k * 0.02, 0.04 * math.sin(a)),
                      ((r - tire) * math.cos(a), 0, (r - tire) * math.sin(a)), 0.0022, mat_spoke))
    g.append(_cyl((0, -0.035, 0), (0, 0.035, 0), 0.05, mat_hub))
    return "".join(g)


def bicycle(rng: np.random.Generator) -> ObjectModel:
    """A bicycle pushed forward by its saddle; both wheels roll (N* = 3)."""
    r = rng.uniform(0.31, 0.35)
    wb = rng.uniform(1.0, 1.1)          # wheelbase
    travel = rng.uniform(0.6, 0.9)
    fx, rx = wb / 2, -wb / 2
    bb = (rx + 0.42, 0, r - 0.02)         # bottom bracket
    seat_top = (rx + 0.3, 0, r + 0.55)
    head_top = (fx - 0.12, 0, r + 0.55)
    head_bot = (fx - 0.08, 0, r + 0.38)
    tube = 0.018
    frame = "".join([
        _cap(bb, seat_top, tube, "frame"), _cap(seat_top, head_top, tube, "frame"), _cap(bb, head_bot, tube * 1.2, "frame"),
        _cap(head_bot, head_top, tube, "frame"), _cap(bb, (rx, -0.04, r), 0.012, "frame"), _cap(bb, (rx, 0.04, r), 0.012, "frame"),
        _cap(seat_top, (rx, -0.04, r), 0.011, "frame"), _cap(seat_top, (rx, 0.04, r), 0.011, "frame"),
        _cap(head_bot, (fx, -0.04, r), 0.013, "frame"), _cap(head_bot, (fx, 0.04, r), 0.013, "frame"),
        _cap(head_top, (head_top[0] - 0.05, 0, head_top[2] + 0.12), 0.014, "frame"),
        _cap((head_top[0] - 0.05, -0.25, head_top[2] + 0.12), (head_top[0] - 0.05, 0.25, head_top[2] + 0.12), 0.014, "bar"),
        _cap(seat_top, (seat_top[0] - 0.03, 0, seat_top[2] + 0.1), 0.012, "bar"),
        f'<geom type="ellipsoid" pos="{_f(seat_top[0] - 0.03, 0, seat_top[2] + 0.12)}" size="0.13 0.07 0.025" material="saddle"/>',
        _box((bb[0] + 0.12, -0.03, bb[2] + 0.2), (0.085, 0.003, 0.085), "plate"),  # tag plate on the down tube
        _cyl((bb[0], -0.05, bb[2]), (bb[0], 0.05, bb[2]), 0.06, "bar"),
        f'<site name="saddle_grip" pos="{_f(seat_top[0] - 0.05, -0.02, seat_top[2] + 0.17)}" size="0.01"/>',
    ])
    wheels = "".join(
        f'<body name="{n}" pos="{_f(x, 0, r)}"><joint name="{n}_spin" type="hinge" axis="0 1 0"/>'
        + _wheel(n, r, 0.022, "tire", "spoke", "hub") + "</body>"
        for n, x in (("front_wheel", fx), ("rear_wheel", rx))
    )
    start = -travel / 2
    body = (f'<body name="frame" pos="{_f(start, 0, 0)}"><joint name="frame_push" type="slide" axis="1 0 0" range="-2 2"/>'
            f'{frame}{wheels}</body>')
    xml = _doc("bicycle", ["frame", "bar", "saddle", "plate", "tire", "spoke", "hub"], body)
    tags = [
        TagSpec("frame", np.array([bb[0] + 0.12, -0.033, bb[2] + 0.2]), FACE_FRONT, 0.13),
        TagSpec("front_wheel", np.array([0.0, -0.035, 0.0]), FACE_FRONT, 0.07),
        TagSpec("rear_wheel", np.array([0.0, -0.035, 0.0]), FACE_FRONT, 0.07),
    ]
    act = Action({"frame_push": (0.0, travel), "front_wheel_spin": (0.0, travel / r), "rear_wheel_spin": (0.0, travel / r)},
                 "saddle_grip", {"frame_push": "prismatic", "front_wheel_spin": "revolute", "rear_wheel_spin": "revolute"})
    return ObjectModel(
        name="bicycle", spec=_spec(xml), parts=["frame", "front_wheel", "rear_wheel"],
        joints={"frame": "frame_push", "front_wheel": "front_wheel_spin", "rear_wheel": "rear_wheel_spin"},
        parents={"frame": "world", "front_wheel": "frame", "rear_wheel": "frame"}, tags=tags, actions=[act],
        initial={"frame_push": 0.0, "front_wheel_spin": 0.0, "rear_wheel_spin": 0.0},
        materials={"frame": ("painted", _colour(rng, [0.1] * 3, [0.95] * 3)), "bar": ("metal", (0.55, 0.55, 0.58)),
                   "saddle": ("dark_plastic", (0.05, 0.05, 0.05)), "plate": ("painted", (0.95, 0.95, 0.95)),
                   "tire": ("rubber", (0.05, 0.05, 0.05)), "spoke": ("metal", (0.7, 0.7, 0.72)),
                   "hub": ("dark_plastic", (0.12, 0.12, 0.13))},
        nouns={"frame": "bicycle frame", "front_wheel": "front wheel", "rear_wheel": "back wheel"}, variant="push",
        azimuth_range=(-20, 20), elevation_range=(8, 20), framing=0.95,
    )


# -------------------------------------------------------------------------------------------
def office_chair(rng: np.random.Generator) -> ObjectModel:
    """An office chair: the seat swivels on the static base, the backrest reclines (N* = 2)."""
    sh = rng.uniform(0.45, 0.52)
    sw = rng.uniform(0.46, 0.52)
    bh = rng.uniform(0.45, 0.55)
    swivel = math.radians(rng.uniform(40, 70)) * (1 if rng.random() < 0.5 else -1)
    recline = math.radians(rng.uniform(15, 25))
    base = "".join(
        _cap((0, 0, 0.07), (0.3 * math.cos(a), 0.3 * math.sin(a), 0.06), 0.022, "chair_base")
        + f'<geom type="sphere" pos="{_f(0.3 * math.cos(a), 0.3 * math.sin(a), 0.03)}" size="0.03" material="chair_base"/>'
        for a in np.linspace(0, 2 * math.pi, 6)[:-1] + rng.uniform(0, 1)
    ) + _cyl((0, 0, 0.07), (0, 0, sh - 0.06), 0.025, "piston")
    back = (
        _box((0, 0, bh / 2), (sw / 2 - 0.02, 0.03, bh / 2), "backrest")
        + f'<site name="back_grip" pos="{_f(0.1, 0.05, bh - 0.02)}" size="0.01"/>'
    )
    seat = (
        _box((0, 0, 0), (sw / 2, sw / 2, 0.045), "cushion")
        + _box((0, sw / 2 + 0.03, 0.05), (0.04, 0.02, 0.08), "chair_base")
        + f'<body name="backrest" pos="{_f(0, sw / 2 + 0.04, 0.1)}">'
        f'<joint name="back_recline" type="hinge" axis="-1 0 0" range="0 0.6"/>{back}</body>'
        + f'<site name="seat_grip" pos="{_f(sw / 2 + 0.015, -sw / 4, 0.05)}" size="0.01"/>'
    )
    body = base + f'<body name="seat" pos="{_f(0, 0, sh)}"><joint name="seat_swivel" type="hinge" axis="0 0 1" range="-3.2 3.2"/>{seat}</body>'
    xml = _doc("office_chair", ["chair_base", "piston", "cushion", "backrest"], body)
    tags = [TagSpec("seat", np.array([0.0, -sw / 2, 0.0]), FACE_FRONT, 0.07),
            TagSpec("backrest", np.array([0.0, -0.03, bh * 0.6]), FACE_FRONT, 0.1)]
    order = [0, 1] if rng.random() < 0.5 else [1, 0]
    prog = [Action({"seat_swivel": (0.0, swivel)}, "seat_grip", {"seat_swivel": "revolute"}),
            Action({"back_recline": (0.0, recline)}, "back_grip", {"back_recline": "revolute"})]
    fabric = _colour(rng, [0.1] * 3, [0.8] * 3)
    return ObjectModel(
        name="office_chair", spec=_spec(xml), parts=["seat", "backrest"],
        joints={"seat": "seat_swivel", "backrest": "back_recline"}, parents={"seat": "world", "backrest": "seat"},
        tags=tags, actions=[prog[k] for k in order], initial={"seat_swivel": 0.0, "back_recline": 0.0},
        materials={"chair_base": ("dark_plastic", (0.06, 0.06, 0.06)), "piston": ("metal", (0.5, 0.5, 0.52)),
                   "cushion": ("fabric", fabric), "backrest": ("fabric", fabric)},
        nouns={"seat": "seat", "backrest": "backrest"}, variant="swivel_recline" if order == [0, 1] else "recline_swivel",
        azimuth_range=(-30, 30), elevation_range=(15, 30), framing=1.1,
    )


BUILTINS: dict[str, Callable[[np.random.Generator], ObjectModel]] = {
    "door": door,
    "chair": chair,
    "refrigerator": refrigerator,
    "microwave": microwave,
    "drawer": drawer,
    "monitor": monitor,
    "bicycle": bicycle,
    "office_chair": office_chair,
}
"""Built-in object name -> builder."""

N_PARTS = {"door": 1, "chair": 1, "refrigerator": 1, "microwave": 1, "drawer": 2, "monitor": 3, "bicycle": 3,
           "office_chair": 2}
