"""Synthetic narrated RGB-D demonstrations rendered with MuJoCo.

Public API (stable)::

    from kinograph.sim import simulate, builtin_names, Knobs
    res = simulate("door", "out/door", seed=0, frames=10, width=160, height=120, fps=30.0,
                   depth_noise=1.0, clutter=5, hand=True)          # -> SimResult
    res.path, res.n_frames, res.captions

``simulate(object_name_or_path, out_dir, seed=0, frames=None, width=640, height=480, fps=30.0,
force=False, preview=None, png_compression=1, **knobs)``; see ``docs/sim.md``.
"""

import os as _os


def _pick_gl() -> None:
    """Offscreen GL for MuJoCo (must run before `import mujoco`): EGL, else OSMesa."""
    if "MUJOCO_GL" not in _os.environ:
        import ctypes
        import ctypes.util

        backend = "egl"
        try:
            ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        except OSError:
            backend = "osmesa"
        _os.environ["MUJOCO_GL"] = backend
    if _os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
        _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])


_pick_gl()

from kinograph.sim.core import SimResult, builtin_names, simulate
from kinograph.sim.scene import Knobs

__all__ = ["simulate", "builtin_names", "Knobs", "SimResult"]
