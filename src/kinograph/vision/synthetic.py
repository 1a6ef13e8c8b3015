"""A tiny analytic RGB-D renderer of textured planar patches moving rigidly — a test bed for the
vision pipeline that needs no physics engine (exact ground truth, any length, any noise).

A patch is a w×h rectangle in its local x-y plane; its pose (R, t) maps local points into the
camera frame (OpenCV axes, metres). Rendering casts one ray per pixel, keeps the nearest patch
hit, and samples the patch's random texture bilinearly (cv2.remap).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from kinograph.vision.geometry import Intrinsics

Pose = tuple[np.ndarray, np.ndarray]


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@dataclass(frozen=True)
class Patch:
    """name; size (w, h) metres; pose(frame) -> (R, t) or None when absent; texture seed;
    group: the rigid body it belongs to (several patches may form one body); image: an RGB
    picture (e.g. an AprilTag with its white margin) covering the patch once, top row at +y."""

    name: str
    size: tuple[float, float]
    pose: Callable[[int], Pose | None]
    seed: int
    group: str
    image: np.ndarray | None = None  # (h, w, 3) uint8 stretched over the patch instead of a tiled texture


def _texture(seed: int, n: int = 256) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = rng.random((n // 4, n // 4)).astype(np.float32)
    t = cv2.resize(t, (n, n), interpolation=cv2.INTER_CUBIC)
    t += 0.5 * cv2.GaussianBlur(rng.random((n, n)).astype(np.float32), (0, 0), 1.2)
    t = (t - t.min()) / (t.max() - t.min())
    base = rng.random(3) * 0.6 + 0.2
    rgb = np.clip((0.35 + 0.9 * t[..., None]) * base[None, None, :] * 255, 0, 255).astype(np.uint8)
    return rgb


class Scene:
    """Render patches through a pinhole camera. ``render(frame)`` -> (rgb uint8, depth m float32,
    label int16 (-1 = nothing, else patch index))."""

    def __init__(self, patches: list[Patch], intr: Intrinsics, texture_density: float = 200.0):
        self.patches = patches
        self.intr = intr
        self.textures = [_texture(p.seed) if p.image is None else p.image for p in patches]
        self.density = texture_density  # texture pixels per metre
        H, W = intr.height, intr.width
        u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        self.rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)

    def render(self, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H, W = self.intr.height, self.intr.width
        depth = np.full((H, W), np.inf, np.float32)
        rgb = np.zeros((H, W, 3), np.uint8)
        label = np.full((H, W), -1, np.int16)
        for k, p in enumerate(self.patches):
            pose = p.pose(frame)
            if pose is None:
                continue
            R, t = pose
            n = R[:, 2]
            den = self.rays @ n.astype(np.float32)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.float32(n @ t) / den
            X = self.rays * s[..., None] - t.astype(np.float32)
            loc = X @ R.astype(np.float32)  # R^T (X - t)
            w, h = p.size
            hit = (s > 0) & (np.abs(loc[..., 0]) <= w / 2) & (np.abs(loc[..., 1]) <= h / 2) & (s < depth)
            if not hit.any():
                continue
            tex = self.textures[k]
            if p.image is None:
                n_t = tex.shape[0]
                mx = (loc[..., 0] * self.density) % n_t
                my = (loc[..., 1] * self.density) % n_t
                img = cv2.remap(tex, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            else:
                th, tw = tex.shape[:2]
                mx = (loc[..., 0] / w + 0.5) * tw - 0.5
                my = (0.5 - loc[..., 1] / h) * th - 0.5
                img = cv2.remap(tex, mx.astype(np.float32), my.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            depth[hit] = s[hit]
            rgb[hit] = img[hit]
            label[hit] = k
        depth[~np.isfinite(depth)] = 0.0
        return rgb, depth, label

    def group_pose(self, group: str, frame: int) -> Pose | None:
        """Pose of the first patch of ``group`` (the body frame of that rigid group)."""
        for p in self.patches:
            if p.group == group:
                return p.pose(frame)
        raise KeyError(group)


@dataclass(frozen=True)
class SynthFrame:
    """Same fields as :class:`kinograph.io.demo.Frame`."""

    index: int
    rgb: np.ndarray
    depth: np.ndarray
    tag_mask: np.ndarray | None = None
    time: float = 0.0


def frames(scene: Scene, n_frames: int, rng: np.random.Generator, depth_noise: float = 0.001,
           hole_fraction: float = 0.0, fps: float = 30.0) -> Iterator[SynthFrame]:
    """Stream rendered frames with Kinect-like depth noise (σ = depth_noise · z² metres, quantised
    to 1 mm) and random holes: ``hole_fraction`` of the pixels (in blobs) read 0."""
    H, W = scene.intr.height, scene.intr.width
    for i in range(n_frames):
        rgb, depth, _ = scene.render(i)
        z = depth.copy()
        good = z > 0
        z[good] += (rng.standard_normal(good.sum()) * depth_noise * z[good] ** 2).astype(np.float32)
        z = np.round(z * 1000) / 1000
        if hole_fraction > 0:
            blob = cv2.GaussianBlur(rng.random((H // 8, W // 8)).astype(np.float32), (0, 0), 1.0)
            blob = cv2.resize(blob, (W, H), interpolation=cv2.INTER_LINEAR)
            z[blob < np.quantile(blob, hole_fraction)] = 0.0
        noise = rng.normal(0, 2.0, rgb.shape)
        rgb = np.clip(rgb + noise, 0, 255).astype(np.uint8)
        yield SynthFrame(i, rgb, z.astype(np.float32), None, i / fps)


def _smooth(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def door_scene(intr: Intrinsics, n_frames: int, angle: float = 1.0, hand: bool = True) -> Scene:
    """A wall at 2.2 m, a door 0.8×1.4 m hinged on its left edge swinging ``angle`` rad towards
    the camera between 15 % and 85 % of the video, and (optionally) a two-link 'hand/arm'
    that reaches the handle, moves with it while wobbling, and withdraws."""
    hinge = np.array([-0.45, 0.0, 1.9])

    def door(f: int) -> Pose:
        a = angle * _smooth((f / max(n_frames - 1, 1) - 0.15) / 0.7)
        R = rot_y(a)
        return R, hinge + R @ np.array([0.4, 0.0, 0.0])

    def handle(f: int) -> np.ndarray:
        R, t = door(f)
        return t + R @ np.array([0.33, 0.05, -0.08])

    def hand_pose(f: int, link: int) -> Pose | None:
        s = f / max(n_frames - 1, 1)
        if not 0.08 <= s <= 0.92:
            return None
        reach = _smooth((s - 0.08) / 0.07) * (1 - _smooth((s - 0.85) / 0.07))
        h = handle(f)
        away = np.array([0.5, 0.3, -0.6])
        base = h + (1 - reach) * away
        wob = 0.04 * np.sin(2 * np.pi * 3 * s + link)
        R = rot_z(0.3 * np.sin(2 * np.pi * 2 * s) + link * 0.5) @ rot_y(0.5 * np.sin(2 * np.pi * s))
        off = np.array([0.05 + 0.12 * link, 0.04 + 0.1 * link + wob, -0.05 - 0.05 * link])
        return R, base + off

    patches = [
        Patch("wall", (4.0, 3.0), lambda f: (np.eye(3), np.array([0.0, 0.0, 2.2])), 1, "world"),
        Patch("door", (0.8, 1.4), door, 2, "door"),
    ]
    if hand:
        patches += [
            Patch("hand", (0.09, 0.1), lambda f: hand_pose(f, 0), 3, "hand"),
            Patch("forearm", (0.1, 0.25), lambda f: hand_pose(f, 1), 4, "hand"),
        ]
    return Scene(patches, intr)


def drawers_scene(intr: Intrinsics, n_frames: int, travel: float = 0.25) -> Scene:
    """A static cabinet (wall + frame) and two drawer fronts that slide out (towards the camera)
    one after the other by ``travel`` metres."""

    def drawer(k: int) -> Callable[[int], Pose]:
        def pose(f: int) -> Pose:
            s = f / max(n_frames - 1, 1)
            lo = 0.1 + 0.45 * k
            x = travel * _smooth((s - lo) / 0.35)
            return np.eye(3), np.array([0.0, -0.25 + 0.5 * k, 1.6 - x])

        return pose

    patches = [
        Patch("wall", (4.0, 3.0), lambda f: (np.eye(3), np.array([0.0, 0.0, 2.0])), 11, "world"),
        Patch("drawer1", (0.9, 0.42), drawer(0), 12, "drawer1"),
        Patch("drawer2", (0.9, 0.42), drawer(1), 13, "drawer2"),
    ]
    return Scene(patches, intr)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def monitor_scene(intr: Intrinsics, n_frames: int, swivel: float = 0.5, lift: float = 0.09,
                  tilt: float = 0.35, order: tuple[str, ...] = ("lift", "swivel", "tilt")) -> Scene:
    """A wall at 2.4 m and a monitor screen 0.5×0.3 m at 1.6 m whose stand nobody sees: the base
    swivels ``swivel`` rad about the vertical (camera -y) through the stand, the neck lifts the
    screen ``lift`` m along it, the screen tilts ``tilt`` rad about a horizontal axis at the
    neck's top — one joint at a time, in ``order``, each over a fifth of the video."""
    stand = np.array([0.0, 0.0, 1.65])  # the vertical axis's point (behind the screen)
    top0 = np.array([0.0, 0.0, 1.65])  # the tilt hinge (the neck's top) at zero

    def q(name: str, f: int) -> float:
        i = order.index(name)
        s = f / max(n_frames - 1, 1)
        lo = 0.1 + 0.28 * i
        return _smooth((s - lo) / 0.2)

    def screen(f: int) -> Pose:
        Rs = rot_y(swivel * q("swivel", f))
        Rt = rot_x(tilt * q("tilt", f))
        up = np.array([0.0, -1.0, 0.0])
        # T = swivel(about stand) · lift · tilt(about top0), applied to the screen's own frame
        R = Rs @ Rt
        centre = np.array([0.0, 0.0, 1.6])
        c = Rt @ (centre - top0) + top0 + lift * q("lift", f) * up
        c = Rs @ (c - stand) + stand
        return R, c

    patches = [
        Patch("wall", (4.0, 3.0), lambda f: (np.eye(3), np.array([0.0, 0.0, 2.4])), 21, "world"),
        Patch("screen", (0.5, 0.3), screen, 22, "screen"),
    ]
    return Scene(patches, intr)


def apriltag_image(tag_id: int, pixels: int = 120, margin: int = 20) -> np.ndarray:
    """RGB picture of AprilTag 36h11 ``tag_id``: the marker (``pixels`` wide) inside a white
    margin. The black square's edge is pixels / (pixels + 2·margin) of the picture's."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    m = cv2.aruco.generateImageMarker(d, tag_id, pixels)
    m = cv2.copyMakeBorder(m, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)
    return cv2.cvtColor(m, cv2.COLOR_GRAY2RGB)
