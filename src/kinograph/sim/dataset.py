"""Dataset presets, rendered in parallel: the paper's 28 demonstrations (Table I counts), and the
objects benchmark's splits of random articulated objects (:mod:`kinograph.sim.families`).

The objects splits are disjoint by construction: every demo's seed derives from (dataset seed,
split, family, index) with the split's own code, so no train demo is a test demo; ``objects-quick``
is the first 7 demos of each family of ``objects-test``."""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinograph.errors import InputError
from kinograph.io.atomic import output_dir, write_text

PRESETS: dict[str, dict[str, int]] = {
    # Table I: door 2, chair 3, refrigerator 4, microwave 2, drawer 2, monitor 6, bicycle 6, office chair 3
    "paper": {"door": 2, "chair": 3, "refrigerator": 4, "microwave": 2, "drawer": 2, "monitor": 6, "bicycle": 6,
              "office_chair": 3},
    "mini": {"door": 1, "chair": 1, "refrigerator": 1, "microwave": 1, "drawer": 1, "monitor": 1, "bicycle": 1,
             "office_chair": 1},
}
# the objects benchmark: demos per family of each split (split code, count)
OBJECT_SPLITS: dict[str, tuple[int, int]] = {"objects-train": (1, 12), "objects-test": (2, 24), "objects-quick": (2, 7)}


# third-party fixtures, split by fixture (kinograph.sim.thirdparty): demos per object per split
THIRD_PARTY_SPLITS: dict[str, tuple[tuple[str, ...], int]] = {
    # objects that share a fixture's files stay in one split: the kitchen's hinge cabinet and its
    # oven (knobs, light switch) train; robosuite's door (with and without its latch), the
    # microwave and the slide cabinet test
    "objects-train": (("kitchen:hinge-cabinet", "kitchen:hinge-cabinet-left", "kitchen:hinge-cabinet-right",
                       "kitchen:knob1", "kitchen:knob2", "kitchen:knob3", "kitchen:knob4", "kitchen:light-switch"), 2),
    "objects-test": (("robosuite:door", "kitchen:microwave", "kitchen:slide-cabinet", "robosuite:door-lock"), 4),
    "objects-quick": (("robosuite:door", "kitchen:microwave", "kitchen:slide-cabinet", "robosuite:door-lock"), 2),
}


def _object_presets() -> dict[str, dict[str, int]]:
    from kinograph.sim.families import FAMILIES, PREFIX

    out = {}
    for name, (_, n) in OBJECT_SPLITS.items():
        objs, m = THIRD_PARTY_SPLITS[name]
        out[name] = {**{PREFIX + f: n for f in FAMILIES}, **{o: m for o in objs}}
    return out


PRESETS.update(_object_presets())


@dataclass(frozen=True)
class Job:
    name: str        # directory name, e.g. "monitor_03"
    object: str
    seed: int
    frames: int | None
    width: int
    height: int
    fps: float
    knobs: tuple[tuple[str, object], ...] = ()   # realism knobs of this demo (kinograph.sim.scene.Knobs)


def render_version() -> str:
    """A short hash of what a rendering depends on: the simulator's source and data files and
    MuJoCo's version. Cached renders are kept under it, so a change to any of them renders afresh
    instead of reusing demos the code would no longer make."""
    import hashlib

    import mujoco

    root = Path(__file__).parent
    h = hashlib.sha1(mujoco.__version__.encode())
    for f in sorted(root.glob("*.py")) + sorted(p for p in (root.parent / "data" / "sim").rglob("*") if p.is_file()):
        h.update(f.relative_to(root.parent).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:8]


def _demo_name(obj: str, k: int) -> str:
    stem = obj[len("random:"):] if obj.startswith("random:") else obj.replace(":", "-")
    return f"{stem}_{k:02d}"


def _scene_knobs(ss: np.random.SeedSequence) -> tuple[tuple[str, object], ...]:
    """The objects benchmark's per-demo scene: lighting and clutter (its own stream)."""
    rng = np.random.default_rng(ss)
    return (("light", round(float(rng.uniform(0.6, 1.4)), 3)), ("clutter", int(rng.integers(0, 9))),
            ("sensor", "random"))


def jobs_for(preset: str, seed: int, frames: int | None = None, width: int = 640, height: int = 480,
             fps: float = 30.0) -> list[Job]:
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; presets are {', '.join(sorted(PRESETS))}")
    jobs = []
    split = OBJECT_SPLITS.get(preset, (0, 0))[0]
    for oi, (obj, count) in enumerate(PRESETS[preset].items()):
        for k in range(count):
            if split:
                ss = np.random.SeedSequence([int(seed), split, oi, k])
                s = int(ss.generate_state(1)[0])
                jobs.append(Job(_demo_name(obj, k), obj, s, frames, width, height, fps, _scene_knobs(ss.spawn(1)[0])))
            else:
                s = int(np.random.SeedSequence([int(seed), oi, k]).generate_state(1)[0])
                jobs.append(Job(f"{obj}_{k:02d}", obj, s, frames, width, height, fps))
    return jobs


def check_installed(preset: str) -> None:
    """The third-party packages a preset's objects need are installed (else one clear line)."""
    from kinograph.sim import thirdparty

    missing = sorted(o for o in PRESETS[preset] if thirdparty.handles(o) and o not in thirdparty.available())
    if missing:
        raise InputError(f"preset {preset}: {missing[0]} (and {len(missing) - 1} more) needs the third-party object "
                         f"packages: pip install 'kinograph[objects]'" if len(missing) > 1 else
                         f"preset {preset}: {missing[0]} needs its third-party package: pip install 'kinograph[objects]'")


def _run(job: Job, root: str) -> dict:
    from kinograph.sim.core import simulate

    res = simulate(job.object, Path(root) / job.name, seed=job.seed, frames=job.frames, width=job.width,
                   height=job.height, fps=job.fps, **dict(job.knobs))
    return {"name": job.name, "object": job.object, "seed": job.seed, "n_frames": res.n_frames, "n_parts": res.n_parts,
            "caption": res.captions[0],
            "_timing": {"render_ms_median": 1000 * float(np.median(res.render_s)),
                        "frame_ms_median": 1000 * float(np.median(res.frame_s)), "seconds": res.total_s}}


def _rendered(reuse: Sequence[str | os.PathLike], frames: int | None, width: int, height: int,
              fps: float) -> dict[tuple[str, str, int], tuple[Path, dict]]:
    """The demos of already rendered datasets (their index.json) at these render settings, by
    (name, object, seed): rendering is deterministic, so the same job gives the same demo."""
    out: dict[tuple[str, str, int], tuple[Path, dict]] = {}
    for root in reuse:
        try:
            index = json.loads((Path(root) / "index.json").read_text())
        except (OSError, ValueError):
            continue
        if (index.get("frames"), index.get("width"), index.get("height"), index.get("fps")) != (frames, width, height, fps):
            continue
        for r in index.get("demos", []):
            d = Path(root) / str(r.get("name", ""))
            if (d / "groundtruth.json").is_file():
                out.setdefault((r["name"], r["object"], int(r["seed"])), (d, r))
    return out


def _copy_demo(src: Path, dst: Path) -> None:
    """``src`` copied to ``dst`` as hard links where the file system allows (else copied)."""
    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)


def build_dataset(preset: str, out: str | os.PathLike, seed: int = 0, workers: int = 1, force: bool = False,
                  frames: int | None = None, width: int = 640, height: int = 480, fps: float = 30.0,
                  progress: Callable[[dict], None] | None = None, reuse: Sequence[str | os.PathLike] = ()) -> dict:
    """Render every demo of ``preset`` into ``out/<object>_<k>/`` plus ``out/index.json``.

    Deterministic for a seed (each demo's seed derives from (seed, object, k)). The whole dataset
    is written to a temporary directory and moved into place at the end. ``reuse``: datasets
    already rendered (e.g. ``objects-quick``, the first demos of ``objects-test``); a demo they
    hold with the same name, object, seed and render settings is copied, not rendered again.
    """
    jobs = jobs_for(preset, seed, frames, width, height, fps)
    check_installed(preset)
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    t0 = time.perf_counter()
    rows: list[dict] = []
    done = _rendered(reuse, frames, width, height, fps)
    with output_dir(out, force=force) as tmp:
        for j in [j for j in jobs if (j.name, j.object, j.seed) in done]:
            src, row = done[(j.name, j.object, j.seed)]
            _copy_demo(src, Path(tmp) / j.name)
            r = {**row, "_timing": {"render_ms_median": 0.0, "frame_ms_median": 0.0, "seconds": 0.0, "reused": str(src)}}
            rows.append(r)
            if progress:
                progress(r)
        jobs = [j for j in jobs if (j.name, j.object, j.seed) not in done]
        if workers == 1:
            for j in jobs:
                r = _run(j, str(tmp))
                rows.append(r)
                if progress:
                    progress(r)
        else:
            from kinograph.io.pool import process_pool

            with process_pool(workers) as ex:
                futs = [ex.submit(_run, j, str(tmp)) for j in jobs]
                for fu in as_completed(futs):
                    r = fu.result()
                    rows.append(r)
                    if progress:
                        progress(r)
        rows.sort(key=lambda r: r["name"])
        timing = {r["name"]: r.pop("_timing") for r in rows}
        index = {"preset": preset, "seed": int(seed), "n_demos": len(rows), "counts": PRESETS[preset],
                 "frames": frames, "width": width, "height": height, "fps": fps, "demos": rows}
        write_text(Path(tmp) / "index.json", json.dumps(index, indent=1) + "\n")  # deterministic: no timings
    return {**index, "timing": timing, "seconds": time.perf_counter() - t0}
