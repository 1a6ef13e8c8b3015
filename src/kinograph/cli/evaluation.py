"""CLI of the evaluation stage: ``kinograph bench --preset paper`` (the paper's Tables I and II)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from kinograph.cli import app, bench_app, console, progress_bar  # noqa: F401
from kinograph.cli.text import plain


@bench_app.callback(invoke_without_command=True)
def bench(
    ctx: typer.Context,
    preset: Optional[str] = typer.Option(None, "--preset", help="Reproduce the paper's Tables I and II on this dataset preset ('paper': 28 demos x 5 captions; 'mini': one demo per object)."),
    data: Optional[Path] = typer.Option(None, "--data", help="An already rendered dataset directory (kinograph dataset --out DIR; its preset is read from its index.json). Default: render the preset into the cache (~/.cache/kinograph/bench/), reused on later runs."),
    out: Path = typer.Option(Path("bench-out"), "--out", help="Directory for bench.md, bench.json and bench.png (created; files replaced)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the full JSON result here."),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes over demos (rendering and evaluation)."),
    frames: Optional[int] = typer.Option(None, "--frames", min=10, help="Render every demo with exactly N frames (default: each motion's natural length). Ignored with --data."),
    width: int = typer.Option(640, "--width", min=64, help="Rendered image width in pixels (ignored with --data)."),
    height: int = typer.Option(480, "--height", min=48, help="Rendered image height in pixels (ignored with --data)."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed (each demo's seed derives from it)."),
    noun_evidence: bool = typer.Option(True, "--noun-evidence/--no-noun-evidence", help="Let head nouns resolve ambiguous verbs, as kinograph learn does (off: verbs only, as in the paper)."),
    tags: bool = typer.Option(True, "--tags/--no-tags", help="Also build the AprilTag graph G* and score against it (the paper's ground-truth path)."),
    groundings: Optional[str] = typer.Option(None, "--groundings", help="Comma-separated Table II language settings (default: dictionary, hard-glove and soft-glove, plus hard-minilm and soft-minilm when MiniLM is installed). Table I's 'ours' is hard-glove."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars on stderr."),
    readme: Optional[Path] = typer.Option(None, "--readme", help="Also replace the bench-paper section of this README with the tables."),
    executor: str = typer.Option("local", "--executor", help="Where the demos are evaluated: local (--workers processes) or ray (a local Ray instance with --workers CPUs, or the cluster at --address; pip install 'kinograph[ray]')."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address (auto, HOST:PORT or ray://HOST:PORT) for --executor ray."),
) -> None:
    """Benchmarks that print tables (speed, memory, accuracy).

    With --preset: the paper's Table I (N*, N_v, S_v, S_h, S_s, e_param) and Table II (Success /
    Ambig. / WA per grounder over 5 captions), scored against groundtruth.json and the AprilTag
    graph G*, printed beside the paper's numbers and written as markdown, JSON and PNG.
    """
    if ctx.invoked_subcommand is not None:
        return
    from kinograph.cli.checks import check_output_dir, check_output_file, check_readme, check_seed
    from kinograph.errors import InputError

    if preset is None and data is not None:
        from kinograph.eval.paper import dataset_preset

        if not data.is_dir():
            raise InputError(f"--data {data}: no such dataset directory")
        preset = dataset_preset(data)  # a dataset rendered by `kinograph dataset` names its preset
        if preset is None:
            has_index = (data / "index.json").is_file()
            raise InputError(f"--data {data}: {'its index.json names no preset' if has_index else 'no index.json (not written by kinograph dataset)'}: "
                             f"give --preset paper|mini (which preset's tables to print)")
    if preset is None:
        given = [g for g in _given_options(ctx) if g != "--progress"]  # display only: help as before
        if given:
            raise InputError(f"bench: {given[0]} needs --preset paper|mini (or a subcommand: "
                             f"{', '.join(sorted(bench_app_commands()))})")
        typer.echo(ctx.get_help())
        raise typer.Exit(0)
    from rich.progress import TextColumn

    from kinograph.eval.paper import (BenchConfig, ensure_dataset, find_demos, parse_groundings, rich_tables,
                                      run_paper_bench, write_outputs)
    from kinograph.sim.dataset import jobs_for

    # bad values fail before any long work (the outputs are written at the end, after the benchmark)
    chosen = parse_groundings(groundings)
    check_seed(seed)
    jobs_for(preset, seed)  # the preset name
    if data is not None and data.exists() and not data.is_dir():
        raise InputError(f"--data {data}: is a file, expected a dataset directory")
    check_output_dir(out, replaced=False)
    check_output_file(json_out, "--json")
    check_readme(readme, "bench-paper")
    from kinograph.eval.executor import check_executor, import_ray

    check_executor(executor, workers, address)
    if executor == "ray":
        import_ray()  # (installed?) before the rendering
    con = console()
    err = console(stderr=True)
    t0 = time.perf_counter()

    def bar(label: str):
        return progress_bar(TextColumn("{task.fields[info]}"), enabled=progress)

    render_s = 0.0
    if data is None:
        from kinograph.sim.dataset import jobs_for

        n = len(jobs_for(preset, seed))
        with bar("rendering") as p:
            task = p.add_task("rendering demos", total=n, info="")
            root, render_s, rendered = ensure_dataset(
                preset, None, seed, frames, width, height, workers,
                lambda r: p.update(task, advance=1, info=r["name"]))
        err.print(plain(f"dataset: {root} ({'rendered in %.0f s' % render_s if rendered else 'cached'})"), markup=False)
    else:
        root, _, _ = ensure_dataset(preset, data, seed, frames, width, height, workers)
    paths = find_demos(root)
    cfg = BenchConfig(noun_evidence=noun_evidence, tags=tags, groundings=chosen)
    with bar("evaluating") as p:
        task = p.add_task("evaluating demos", total=len(paths), info="")
        serial = workers == 1 and executor == "local"
        frame_task = p.add_task("  vision frames", total=None, info="") if serial else None

        def on_demo(r):
            p.update(task, advance=1, info=f"{r['name']}: N_v={r['n_vision']}")

        def on_frame(done, total):
            if frame_task is not None:
                p.update(frame_task, completed=done, total=total)

        meta = {"command": _command(preset, data, workers, frames, width, height, noun_evidence, seed), "preset": preset,
                "dataset": str(root), "render_s": render_s, "frames": frames if data is None else None, "seed": seed}
        if executor != "local":
            meta["command"] += f" --executor {executor}" + (f" --address {address}" if address else "")
        result = run_paper_bench(paths, cfg, workers, on_demo, on_frame if serial else None, meta, executor, address)
    result["meta"]["seconds"] = time.perf_counter() - t0
    files = write_outputs(result, out, json_out)
    if readme is not None:
        from kinograph.eval.paper import render_markdown
        from kinograph.eval.readme import update_section

        update_section(readme, "bench-paper", render_markdown(result))
    for t in rich_tables(result):
        con.print(t)
    st = result["stages"]
    con.print("time per stage (s, summed over demos): " + ", ".join(f"{k} {v:.1f}" for k, v in st.items())
              + f"; render {render_s:.1f}; wall total {result['meta']['seconds']:.1f}")
    con.print(plain("wrote " + ", ".join(str(f) for f in files.values())), markup=False)


def _given_options(ctx: typer.Context) -> list[str]:
    """The options of ``ctx`` given on the command line (not defaulted), as their flags."""
    given = []
    for param in ctx.command.params:
        src = ctx.get_parameter_source(param.name)  # typer's own click: compare by name
        if src is not None and getattr(src, "name", "DEFAULT") not in ("DEFAULT", "DEFAULT_MAP"):
            given.append(max(param.opts, key=len))
    return given


def bench_app_commands() -> list[str]:
    """Names of the ``kinograph bench`` subcommands."""
    return [c.name or c.callback.__name__ for c in bench_app.registered_commands]


def _command(preset, data, workers, frames, width, height, noun_evidence, seed: int = 0) -> str:
    parts = ["kinograph bench", f"--preset {preset}"]
    if data is not None:
        parts.append(f"--data {data}")
    else:
        if seed:
            parts.append(f"--seed {seed}")
        if frames:
            parts.append(f"--frames {frames}")
        if (width, height) != (640, 480):
            parts.append(f"--width {width} --height {height}")
    if workers != 1:
        parts.append(f"--workers {workers}")
    if not noun_evidence:
        parts.append("--no-noun-evidence")
    return " ".join(parts)


@bench_app.command("seeds")
def bench_seeds(
    preset: str = typer.Option("paper", "--preset", help="Dataset preset ('paper' or 'mini')."),
    seeds: str = typer.Option("0,1,2", "--seeds", help="Comma-separated dataset seeds; each is rendered into the cache (reused later)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes over demos (rendering and evaluation)."),
    frames: Optional[int] = typer.Option(None, "--frames", min=10, help="Render every demo with exactly N frames (default: each motion's natural length)."),
    width: int = typer.Option(640, "--width", min=64, help="Rendered image width in pixels."),
    height: int = typer.Option(480, "--height", min=48, help="Rendered image height in pixels."),
    tags: bool = typer.Option(False, "--tags/--no-tags", help="Also build the AprilTag graph G* (not used in this table; off saves ~40 % of the time)."),
    out: Path = typer.Option(Path("bench-out"), "--out", help="Directory for seeds.md and seeds.json (created; files replaced)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars on stderr."),
    readme: Optional[Path] = typer.Option(None, "--readme", help="Also replace the bench-seeds section of this README with the table."),
) -> None:
    """Table I totals over several dataset seeds.

    Robustness: the paper bench's Table I totals (S_v, S_h, S_s, e_param) on several dataset
    seeds, with the mean and range — one seed's numbers say little about the next recording.
    """
    import json

    from kinograph.errors import InputError
    from kinograph.eval.paper import (BenchConfig, Grounding, _json_default, ensure_dataset, find_demos,
                                      render_seeds_markdown, run_paper_bench, seed_row, seed_summary)
    from kinograph.cli.checks import check_output_dir, check_readme, check_seed
    from kinograph.io.atomic import write_text
    from kinograph.sim.core import check_render_settings
    from kinograph.sim.dataset import jobs_for

    try:
        seed_list = [int(x) for x in seeds.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--seeds: expected comma-separated integers, got {seeds!r}") from None
    if not seed_list:
        raise InputError("--seeds: give at least one seed")
    if len(set(seed_list)) < len(seed_list):
        raise InputError(f"--seeds: a seed is given twice ({seeds}); each would be counted twice in the summary")
    for s in seed_list:
        check_seed(s, "--seeds")
    jobs_for(preset, 0)  # the preset name
    check_render_settings(width, height, frames)
    check_output_dir(out, replaced=False)
    check_readme(readme, "bench-seeds")
    con = console()
    err = console(stderr=True)
    t0 = time.perf_counter()
    cfg = BenchConfig(tags=tags, groundings=(Grounding("hard", "glove"),))
    rows = []
    for seed in seed_list:
        n = len(jobs_for(preset, seed))
        with progress_bar(enabled=progress) as p:
            task = p.add_task(f"seed {seed}: rendering", total=n)
            root, _, _ = ensure_dataset(preset, None, seed, frames, width, height, workers,
                                        lambda r: p.update(task, advance=1))
            paths = find_demos(root)
            ev = p.add_task(f"seed {seed}: evaluating", total=len(paths))
            result = run_paper_bench(paths, cfg, workers, lambda r: p.update(ev, advance=1), None, {"seed": seed})
        rows.append(seed_row(result))
        r = rows[-1]
        err.print(f"seed {seed}: ours S_h {r['ours_s_h'][0]}/{r['ours_s_h'][1]}, S_s {r['ours_s_s'][0]}/{r['ours_s_s'][1]}")
    cmd = f"kinograph bench seeds --preset {preset} --seeds {','.join(map(str, seed_list))}" + (
        f" --workers {workers}" if workers != 1 else "") + (" --tags" if tags else "") + (
        f" --width {width} --height {height}" if (width, height) != (640, 480) else "") + (
        f" --frames {frames}" if frames is not None else "")
    doc = {"meta": {"command": cmd, "preset": preset, "workers": workers, "width": width, "height": height,
                    "frames": frames, "seconds": time.perf_counter() - t0},
           "seeds": rows, "summary": seed_summary(rows)}
    md = render_seeds_markdown(doc)
    write_text(out / "seeds.md", md)
    write_text(out / "seeds.json", json.dumps(doc, indent=1, default=_json_default) + "\n")
    if readme is not None:
        from kinograph.eval.readme import update_section

        update_section(readme, "bench-seeds", md)
    con.print(md, markup=False)
    con.print(plain(f"wrote {out / 'seeds.md'}, {out / 'seeds.json'}"), markup=False)


@bench_app.command("objects")
def bench_objects(
    split: str = typer.Option("test", "--split", help="Which split: 'test' (reported, never tuned on) or 'train' (for choosing)."),
    quick: bool = typer.Option(False, "--quick", help="The first 7 demos of each family and 2 of each third-party object of the test split (71 demos)."),
    seed: int = typer.Option(0, "--seed", help="Dataset seed (0 is the benchmark; others are fresh draws)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes over demos (rendering and evaluation)."),
    frames: Optional[int] = typer.Option(None, "--frames", min=10, help="Render every demo with exactly N frames (default: each motion's natural length)."),
    width: int = typer.Option(640, "--width", min=64, help="Rendered image width in pixels."),
    height: int = typer.Option(480, "--height", min=48, help="Rendered image height in pixels."),
    out: Path = typer.Option(Path("bench-out"), "--out", help="Directory for objects.md, objects.json, objects.png."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars on stderr."),
    readme: Optional[Path] = typer.Option(None, "--readme", help="Also replace the bench-objects section (train split: bench-objects-train) of this file."),
    executor: str = typer.Option("local", "--executor", help="Where the demos are evaluated: local (--workers processes) or ray (pip install 'kinograph[ray]')."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster address for --executor ray."),
    settings: list[str] = typer.Option([], "--set", help="A vision setting other than its default, NAME=VALUE (a VisionConfig field, e.g. --set min_seen_fraction=0), repeatable: for ablations on the train split."),
) -> None:
    """The objects benchmark (train or test split).

    Random articulated objects of every family and third-party fixtures, scored per family and in total."""
    from kinograph.cli.checks import check_output_dir, check_readme, check_seed
    from kinograph.eval.objects import preset_for, render_markdown, run_objects_bench, table_rows, write_outputs, HEAD
    from kinograph.eval.paper import ensure_dataset, find_demos
    from kinograph.sim.core import check_render_settings
    from kinograph.sim.dataset import jobs_for

    from kinograph.eval.executor import check_executor

    preset = preset_for(split, quick)
    from kinograph.eval.objects import parse_settings, vision_config

    vision = parse_settings(settings)
    vision_config(vision)
    check_executor(executor, workers, address)
    check_seed(seed)
    check_render_settings(width, height, frames)
    check_output_dir(out, replaced=False)
    section = "bench-objects" if split == "test" else f"bench-objects-{split}"  # (--split is checked above)
    check_readme(readme, section)
    con = console()
    err = console(stderr=True)
    t0 = time.perf_counter()
    n = len(jobs_for(preset, seed))
    with progress_bar(enabled=progress) as p:
        task = p.add_task(f"{preset}: rendering", total=n)
        root, render_s, rendered = ensure_dataset(preset, None, seed, frames, width, height, workers,
                                                  lambda r: p.update(task, advance=1))
        paths = find_demos(root)
        ev = p.add_task(f"{preset}: evaluating", total=len(paths))
        cmd = f"kinograph bench objects --split {split}" + (" --quick" if quick else "") + (
            f" --seed {seed}" if seed else "") + (f" --workers {workers}" if workers != 2 else "") + (
            f" --width {width} --height {height}" if (width, height) != (640, 480) else "") + (
            f" --frames {frames}" if frames is not None else "") + "".join(f" --set {x}" for x in settings)
        meta = {"command": cmd, "preset": preset, "split": split, "seed": seed, "workers": workers, "width": width,
                "height": height, "frames": frames, "dataset": str(root), "render_s": render_s,
                "vision_settings": vision}
        if executor != "local":
            meta["command"] += f" --executor {executor}" + (f" --address {address}" if address else "")
        result = run_objects_bench(paths, workers, meta, lambda r: p.update(ev, advance=1), executor, address, vision)
    result["meta"]["seconds"] = time.perf_counter() - t0
    err.print(plain(f"dataset: {root} ({'rendered in %.0f s' % render_s if rendered else 'cached'})"), markup=False)
    files = write_outputs(result, out)
    md = render_markdown(result)
    if readme is not None:
        from kinograph.eval.readme import update_section

        update_section(readme, section, md)
    from rich.table import Table

    tab = Table(title=f"objects benchmark, {split} split ({result['meta']['n_demos']} demos)")
    for h in HEAD:
        tab.add_column(h)
    for r in table_rows(result["aggregate"]):
        tab.add_row(*[c.replace("**", "") for c in r])
    con.print(tab)
    con.print(plain("wrote " + ", ".join(str(f) for f in files)), markup=False)


@bench_app.command("fuzz")
def bench_fuzz(
    cases: int = typer.Option(200, "--cases", min=1, help="Number of malformed inputs to try (spread over the families in turn)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the case generator (the same seed, the same cases)."),
    family: list[str] = typer.Option([], "--family", help="Only these families (repeat): track, caption, demo, model."),
    work: Optional[Path] = typer.Option(None, "--work", help="Directory for the cases (default: a temporary one, removed at the end; failing cases are kept here)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the results (and every failure's command and stderr) as JSON here."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar on stderr."),
) -> None:
    """Every command on malformed inputs: failures, exit codes, memory.

    Runs every command on malformed demo directories, track files, captions and MJCF/URDF models
    (in-process) and check each result: exit 0, 2 or 3, no traceback, one error line naming the file,
    no control character printed, bounded memory, an output directory untouched or complete."""
    import json
    import tempfile

    from rich.table import Table

    from kinograph.cli import main
    from kinograph.cli.checks import check_output_file, check_seed
    from kinograph.errors import InputError
    from kinograph.eval import fuzz as fz
    from kinograph.io.atomic import write_text

    check_seed(seed)
    check_output_file(json_out, "--json")
    families = list(dict.fromkeys(f.strip().lower() for f in family)) or list(fz.FAMILIES)
    unknown = [f for f in families if f not in fz.FAMILIES]
    if unknown:
        raise InputError(f"--family: unknown family {unknown[0]!r} (choose from {', '.join(fz.FAMILIES)})")
    if work is not None and work.exists() and not work.is_dir():
        raise InputError(f"--work {work}: exists and is not a directory")
    tmp = None
    if work is None:
        tmp = tempfile.mkdtemp(prefix="kinograph-fuzz-")  # (kept when a case fails)
        root = Path(tmp)
    else:
        root = work
        root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        with progress_bar(enabled=progress) as p:
            task = p.add_task("fuzzing", total=cases)
            base = fz.Base.make(root / "base")
            sums = fz.fuzz(fz.capture(main), root, cases, seed, families, base, lambda r: p.update(task, advance=1))
    finally:
        if tmp is not None and not any(s.failures for s in locals().get("sums", {}).values()):
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)
    rows = fz.table_rows(sums)
    con = console()
    t = Table(title=f"kinograph bench fuzz — {cases} cases, seed {seed}")
    for c in rows[0]:
        t.add_column(c, justify="left" if c == "family" else "right")
    for r in rows:
        t.add_row(*(str(v) for v in r.values()))
    total_fail = sum(r["failures"] for r in rows)
    t.add_row("all", str(sum(r["cases"] for r in rows)), *(str(sum(r[k] for r in rows)) for k in ("exit 0", "exit 2", "exit 3")),
              str(total_fail), f"{max(r['peak MB'] for r in rows):.1f}", f"{sum(r['seconds'] for r in rows):.1f}")
    con.print(t)
    rss = fz.peak_rss_mb()
    con.print(plain(f"peak resident memory of the process: {rss:.0f} MB; wall {time.perf_counter() - t0:.0f} s; "
                    f"reproduce: kinograph bench fuzz --cases {cases} --seed {seed}"
                    + "".join(f" --family {f}" for f in family)), markup=False)
    failures = [o for s in sums.values() for o in s.failures]
    for o in failures[:20]:
        con.print(plain(f"FAIL {o.case.mutation}: {'; '.join(o.problems)}"), markup=False)
        con.print(plain(f"  kinograph {' '.join(o.case.argv)}"), markup=False)
        last = [ln for ln in o.stderr.splitlines() if ln.strip()][-1:]
        if last:
            con.print(plain(f"  stderr: {last[0][:300]}"), markup=False)
    if failures and tmp is not None:
        con.print(plain(f"failing cases kept in {root}"), markup=False)
    if json_out is not None:
        doc = {"command": f"kinograph bench fuzz --cases {cases} --seed {seed}", "rows": rows, "peak_rss_mb": rss,
               "failures": [{"mutation": o.case.mutation, "argv": o.case.argv, "status": o.status, "problems": o.problems,
                             "stderr": o.stderr[-2000:]} for o in failures]}
        write_text(json_out, json.dumps(doc, indent=1) + "\n")
    if failures:
        raise typer.Exit(1)
