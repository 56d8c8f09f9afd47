"""The command line: ``nishita-jax check|solve|render|fit|export|annual|bench``.

Every command validates the whole scene first; a refused scene (or any other
bad input) prints one line ``nishita-jax: error: <what>`` on stderr, exits
with status 2 and writes no file.  Output paths are checked before anything
is computed, and all outputs of a command are written together at the end,
each through a temporary file renamed into place (`nishita_jax.outputs`): an
output never replaces one of the command's inputs, and a failing or
interrupted run leaves the old files as they were.

The command line computes in float64 (`precision.enable_float64`): its
accuracy targets are set there.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import traceback
from typing import IO, Callable, Sequence

import jax

from . import __version__
from .budget import Job, check_budget, parse_bytes, show_progress
from .devices import device_mesh, parse_devices, start_distributed
from .errors import InputError, UsageError
from . import annual
from .epw import read_epw
from .examples import example_names, example_path, example_weather_path
from .export import export_mitsuba, export_radiance
from .mesh import Mesh, build_mesh
from .outputs import Outputs
from .pictures import check_image_path, write_image
from .pipeline import render_scene, solve_scene
from .precision import enable_float64
from .render import render
from . import reportpage
from .report import scene_job, scene_warnings, describe_scene, fit_summary, solve_summary, write_fit_json, write_solve_csv, write_solve_json
from .scene import MAX_SAMPLES, Scene
from .sensors import Targets, scene_targets
from .scenefile import load_scene
from .supersample import SUPERSAMPLE

__all__ = ["main"]


def _read(args: argparse.Namespace) -> Scene:
    if args.example is not None:
        if args.scene is not None:
            raise UsageError("give either a scene file or --example NAME, not both")
        return load_scene(example_path(args.example))
    if args.scene is None:
        raise UsageError("a scene file (or --example NAME) is required")
    try:
        size = os.stat(args.scene).st_size
    except OSError:
        size = 0  # load_scene names what is wrong
    if size > READ_ANNOUNCE_BYTES:
        print(f"nishita-jax: reading {args.scene} ({size / 1e6:.1f} MB): about {size * READ_SECONDS_PER_BYTE:.0f} s before anything else",
              file=sys.stderr, flush=True)
    return load_scene(args.scene)


#: a scene file larger than this is announced before it is read (200 000 sensors,
#: 12 MB, took 90 s to read and check on this 2-core machine, loaded)
READ_ANNOUNCE_BYTES = 1_000_000
READ_SECONDS_PER_BYTE = 7.5e-6


def _load(args: argparse.Namespace) -> tuple[Scene, Targets, Mesh | None, list[Job]]:
    """The scene of the command line, its targets, its mesh and its jobs, each job refused before any
    work when it does not fit (`budget`), and the scene's warnings printed on stderr.

    ``check`` estimates the jobs of ``solve`` and, with a camera, ``render``; ``export`` needs no mesh.
    """
    t0 = time.perf_counter()
    scene = _read(args)
    mesh = None if args.command == "export" else build_mesh(scene)
    sizes = [("solve" if args.command == "check" else args.command, 0, 0)]
    if args.command in ("check", "render") and scene.camera is not None:
        samples = scene.camera.samples if getattr(args, "samples", None) is None else args.samples
        sizes = sizes[:1] if args.command == "check" else []
        sizes.append(("render", scene.camera.width * scene.camera.height, samples))
    limit = _max_memory(args)
    # the operator the solve will build (`pipeline.prepare`): dense only where it fits in half the limit
    dense = None if limit is None else limit // 2
    if mesh is not None:
        # from the counts, before building millions of targets: a 9-million-point grid refused in seconds
        for command, pixels, samples in sizes:
            check_budget(scene_job(scene, None, mesh, command, pixels=pixels, samples=samples, dense_limit=dense), limit)
    targets = scene_targets(scene)
    for warning in scene_warnings(scene, targets):
        print(f"nishita-jax: warning: {warning}", file=sys.stderr)
    jobs = [scene_job(scene, targets, mesh, command, pixels=pixels, samples=samples, dense_limit=dense) for command, pixels, samples in sizes]
    for job in jobs:
        check_budget(job, limit)  # what check accepts, solve and render can do
        if job.seconds > 30 and args.command != "check":
            print(f"nishita-jax: {job.describe()}", file=sys.stderr)
    args.read_seconds = time.perf_counter() - t0
    return scene, targets, mesh, jobs


def _max_memory(args: argparse.Namespace) -> int | None:
    return None if args.max_memory is None else parse_bytes(args.max_memory)


def _devices(args: argparse.Namespace) -> int | str | None:
    """``--devices``, checked against the devices there are before any work (a `UsageError` beyond them)."""
    devices = parse_devices(args.devices)
    device_mesh(devices)
    return devices


def _writes() -> bool:
    """Does this process write the outputs?  In a `jax.distributed` run only process 0 does
    (every process computes the same replicated numbers)."""
    return jax.process_index() == 0


def _text(write: Callable[[IO[str]], None]) -> Callable[[str], None]:
    """A writer for `Outputs.commit`: `write` to the temporary file opened as text."""
    def writer(path: str) -> None:
        with open(path, "w", newline="") as fh:
            write(fh)

    return writer


# ----------------------------------------------------------------------------- commands


def cmd_check(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    scene, _, mesh, jobs = _load(args)
    assert mesh is not None
    print(describe_scene(scene, mesh, seconds=time.perf_counter() - t0))
    for job in jobs:
        print(job.describe())
    return 0


def _profile(args: argparse.Namespace, stages: dict[str, dict[str, float]]) -> None:
    """With --profile: the seconds of each stage on stderr, as the stages timed them (the JSON's
    ``seconds``, a picture's metadata), after the start of the process and the reading of the scene."""
    if not getattr(args, "profile", False):
        return
    lines = [f"{'start':<24} {_started():8.3f} s   (interpreter and imports)", f"{'read':<24} {args.read_seconds:8.3f} s   (scene, checks, job estimate)"]
    for group, seconds in stages.items():
        for name, value in seconds.items():
            if name != "total":
                lines.append(f"{group + ' ' + name:<24} {value:8.3f} s")
    lines.append(f"{'wall':<24} {_started() + time.perf_counter() - _T_MAIN:8.3f} s")
    print("nishita-jax: profile:\n" + "\n".join("  " + line for line in lines), file=sys.stderr)


#: when `main` started, and how long the process had run before (the imports)
_T_MAIN = time.perf_counter()
_STARTED: list[float] = []


def _started() -> float:
    """Seconds from the process' start to `main` (Linux: /proc; elsewhere 0)."""
    return _STARTED[0] if _STARTED else 0.0


def _process_age() -> float:
    try:
        with open("/proc/self/stat") as fh:
            start_ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def cmd_solve(args: argparse.Namespace) -> int:
    devices = _devices(args)
    scene, _, mesh, _ = _load(args)
    with Outputs(scene.inputs) as outs:
        outs.add("--csv", args.csv if _writes() else None)
        outs.add("--json", args.json if _writes() else None)
        outs.reserve()
        result = solve_scene(scene, error_estimate=True, devices=devices, max_memory=_max_memory(args), mesh=mesh)
        outs.commit({"--csv": _text(lambda fh: write_solve_csv(result, fh)),
                     "--json": _text(lambda fh: write_solve_json(result, fh))})
    if _writes():
        print(solve_summary(result))
        _profile(args, {"solve": result.seconds})
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    check_image_path(args.output)
    if args.exr is not None and not args.exr.lower().endswith(".exr"):
        raise UsageError(f"--exr {args.exr}: the file name must end in .exr")
    devices = _devices(args)
    scene, _, mesh, _ = _load(args)
    with Outputs(scene.inputs) as outs:
        # OpenImageIO picks the format by the file name: the temporaries keep the extension
        outs.add("-o", args.output if _writes() else None, suffix=os.path.splitext(args.output)[1])
        outs.add("--exr", args.exr if _writes() else None, suffix=".exr")
        outs.reserve()
        picture = render_scene(scene, view=args.view, samples=args.samples, isolux=args.isolux, devices=devices,
                               max_memory=_max_memory(args), supersample=args.supersample, mesh=mesh)
        outs.commit({"-o": lambda path: write_image(path, picture, args.view, atomic=False),
                     "--exr": lambda path: write_image(path, picture, args.view, atomic=False)})
    if not _writes():
        return 0
    print(f"wrote {args.output}" + (f" and {args.exr}" if args.exr else "") + f" ({picture.rgb.shape[1]} x {picture.rgb.shape[0]}, view {args.view})")
    _profile(args, {"solve": picture.metadata["solve_seconds"], "render": picture.metadata["seconds"]})
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``nishita-jax report SCENE -o DIR``: the EN 12464-1 results page (`reportpage`), with its plans and picture."""
    reportpage.require_matplotlib()
    scene, _, mesh, _ = _load(args)
    if mesh is not None:
        # the cylinders' planes and the eyes gather like sensors: count them before any work
        check_budget(scene_job(reportpage.with_extra_sensors(scene), None, mesh, "solve"), _max_memory(args))
    with Outputs(scene.inputs) as outs:
        outs.add("-o", args.output, kind="folder")
        outs.reserve()
        assessment = reportpage.assess(scene)
        rgb = None
        if scene.camera is not None and not args.no_picture:
            solved = assessment.result
            rgb = render(solved.scene, solved.prepared.mesh, solved.mesh_indirect, view="illuminance", isolux=True,
                         indirect_rgb=None if solved.channels is None else solved.channels.mesh_indirect).rgb
        written: list[str] = []
        outs.commit({"-o": lambda folder: written.extend(reportpage.write_report(assessment, folder, rgb))})
    print("\n".join(reportpage.report_lines(assessment)))
    print(f"wrote {os.path.join(args.output, 'index.html')} and {len(written) - 1} images")
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    # fit pulls in optimistix, slow to import: only this command pays for it
    from .fit import fit_scene

    devices = _devices(args)
    scene, _, _, _ = _load(args)
    with Outputs(scene.inputs) as outs:
        outs.add("--json", args.json if _writes() else None)
        outs.reserve()
        result = fit_scene(scene, devices=devices, max_memory=_max_memory(args))
        outs.commit({"--json": _text(lambda fh: write_fit_json(result, fh))})
    if _writes():
        print(fit_summary(result))
        _profile(args, {"fit": result.seconds})
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``nishita-jax export SCENE [--radiance DIR] [--mitsuba FILE.xml]``: write the peer scenes.

    The Radiance folder is created if missing (its parent must exist); the
    Mitsuba scene's meshes go to ``<stem>_meshes/`` beside it.  Both are
    written to temporary folders first and moved into place together.
    """
    radiance, mitsuba = args.radiance, args.mitsuba
    if radiance is None and mitsuba is None:
        raise UsageError("export needs --radiance DIR and/or --mitsuba FILE")
    if mitsuba is not None and not mitsuba.lower().endswith(".xml"):
        raise UsageError(f"--mitsuba {mitsuba}: the file name must end in .xml")
    scene, _, _, _ = _load(args)
    written: dict[str, str] = {}
    with Outputs(scene.inputs) as outs:
        outs.add("--radiance", radiance, kind="folder")
        if mitsuba is not None:
            name = os.path.basename(mitsuba)
            outs.add("--mitsuba", mitsuba, kind="entries", entries=[(name, False), (os.path.splitext(name)[0] + "_meshes", True)])
        outs.reserve()

        def radiance_writer(folder: str) -> None:
            written.update(export_radiance(scene, folder))

        outs.commit({"--radiance": radiance_writer,
                     "--mitsuba": lambda folder: export_mitsuba(scene, os.path.join(folder, os.path.basename(mitsuba)))})
    if radiance is not None:
        print(f"wrote {os.path.join(radiance, 'scene.rad')} and {len(written) - 1} more files; run: sh {os.path.join(radiance, 'run.sh')}")
    if mitsuba is not None:
        print(f"wrote {mitsuba}; render each sensor with nishita_jax.export.run_mitsuba")
    return 0


def cmd_annual(args: argparse.Namespace) -> int:
    """``nishita-jax annual SCENE --epw FILE``: daylight autonomy and UDI from a weather file (`annual`)."""
    occupied = annual.parse_hours(args.occupied)
    epw = example_weather_path() if args.epw == "synthetic" else args.epw
    weather = read_epw(epw)
    scene = _read(args)
    # the basis (every sky patch, the ground, at most every sun bin) is what the batch solves for:
    # refused before any work when it does not fit, as for solve
    limit = _max_memory(args)
    basis = annual.basis_lights(args.level, args.sun_level)
    check_budget(scene_job(scene, None, build_mesh(scene), "solve", lights=basis, dense_limit=None if limit is None else limit // 2), limit)
    with Outputs(list(scene.inputs) + [epw]) as outs:
        outs.add("--csv", args.csv)
        outs.add("--json", args.json)
        outs.reserve()
        result = annual.run_annual(scene, weather, threshold=args.threshold, occupied=occupied, level=args.level,
                                   sun_level=args.sun_level)
        outs.commit({"--csv": _text(lambda fh: annual.write_annual_csv(result, fh)),
                     "--json": _text(lambda fh: annual.write_annual_json(result, fh))})
    print(annual.annual_summary(result))
    return 0


def _bench_main(argv: Sequence[str]) -> int:
    # the benchmark's modules (about fifteen, and the scene builders) cost every
    # start of every command about 0.1 s, 2 % of a cold solve: only `bench` pays
    from . import bench

    return int(bench.main(list(argv)) or 0)


def cmd_bench(args: argparse.Namespace) -> int:
    return _bench_main(args.rest)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nishita-jax",
        description="Exact direct illuminance with soft shadows plus diffuse interreflection (Nishita & Nakamae 1985).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scene_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("scene", nargs="?", help="the scene file (TOML)")
        q.add_argument("--example", metavar="NAME", help=f"a shipped scene instead of a file ({', '.join(example_names())})")
        q.add_argument("--max-memory", metavar="SIZE", help="refuse a job whose estimated memory exceeds SIZE (4GiB, 500MB; default: the memory free); "
                                                              "the form factors are tiled (streamed) where dense ones would take more than half of it")

    def device_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("--devices", metavar="N", default="1",
                       help="spread the solve over N devices, or all (jax.devices(): with jax.distributed, every process's; default 1)")

    def profile_arg(q: argparse.ArgumentParser) -> None:
        q.add_argument("--profile", action="store_true", help="print the seconds of each stage on stderr")

    q = sub.add_parser("check", help="validate a scene and print what it holds and its mesh")
    scene_args(q)
    q.set_defaults(func=cmd_check)

    q = sub.add_parser("solve", help="direct and indirect illuminance at the sensors and grids")
    scene_args(q)
    q.add_argument("--csv", metavar="FILE", help="one row per sensor and grid point")
    q.add_argument("--json", metavar="FILE", help="summary: mesh points, bounces, seconds per stage, grid statistics")
    profile_arg(q)
    device_args(q)
    q.set_defaults(func=cmd_solve)

    q = sub.add_parser("render", help="draw the camera's view")
    scene_args(q)
    q.add_argument("-o", "--output", required=True, metavar="IMAGE", help="PNG, JPEG, TIFF or EXR; the format follows the extension")
    q.add_argument("--exr", metavar="FILE", help="also write the physical values (cd/m², lux, face id, depth) as EXR")
    q.add_argument("--view", choices=("luminance", "illuminance", "panels"), default="luminance")
    q.add_argument("--samples", type=int, metavar="N", help="samples per pixel (default: the scene's [camera] samples)")
    q.add_argument("--supersample", choices=SUPERSAMPLE, help="the sub-grid of samples at edges only, or at every pixel "
                   "(default: the scene's [camera] supersample, edges)")
    q.add_argument("--isolux", action="store_true", help="draw isolux lines on the illuminance and panels views")
    profile_arg(q)
    device_args(q)
    q.set_defaults(func=cmd_render)

    q = sub.add_parser("report", help="an HTML page of the EN 12464-1 results, isolux plans and the camera's view (needs [report])")
    scene_args(q)
    q.add_argument("-o", "--output", required=True, metavar="DIR", help="the folder for index.html and its images (made if missing)")
    q.add_argument("--no-picture", action="store_true", help="leave out the camera's view")
    q.set_defaults(func=cmd_report)

    q = sub.add_parser("fit", help="fit the free reflectances to the sensors' measured values")
    scene_args(q)
    q.add_argument("--json", metavar="FILE", help="fitted reflectances, standard errors, residuals, seconds")
    profile_arg(q)
    device_args(q)
    q.set_defaults(func=cmd_fit)

    q = sub.add_parser("export", help="write the scene for Radiance and/or Mitsuba 3, for a second opinion")
    scene_args(q)
    q.add_argument("--radiance", metavar="DIR", help="a Radiance scene, rtrace -I input and run.sh")
    q.add_argument("--mitsuba", metavar="FILE", help="a Mitsuba 3 XML scene (FILE.xml) with one sensor per point")
    q.set_defaults(func=cmd_export)

    q = sub.add_parser("annual", help="daylight autonomy and useful daylight illuminance for a year of a weather file (EPW)")
    scene_args(q)
    q.add_argument("--epw", required=True, metavar="FILE", help="the weather file (.epw or .epw.gz); 'synthetic': the shipped synthetic year")
    q.add_argument("--csv", metavar="FILE", help="one row per sensor and grid point: DA, the UDI bands, the mean illuminance")
    q.add_argument("--json", metavar="FILE", help="summary: weather, patches and sun bins, grid statistics, sensors, seconds")
    q.add_argument("--threshold", type=float, default=300.0, metavar="LUX", help="daylight autonomy's illuminance (default 300)")
    q.add_argument("--occupied", default="8-18", metavar="START-END", help="occupied hours, local standard time, every day (default 8-18)")
    q.add_argument("--level", type=int, default=3, metavar="N", help="sky patches: 4 x 4^N and the ground (default 3: 256)")
    q.add_argument("--sun-level", type=int, default=3, metavar="N", help="sun bins: the occupied ones of 4 x 4^N (default 3: 256)")
    q.set_defaults(func=cmd_annual)

    q = sub.add_parser("bench", help="benchmarks: time against error (nishita-jax bench --help)", add_help=False)
    q.add_argument("rest", nargs=argparse.REMAINDER)
    q.set_defaults(func=cmd_bench)
    return p


def _enable_compilation_cache() -> None:
    """Keep compiled kernels across runs: a cold start of JAX (compilation) would
    otherwise dominate small jobs such as a few dozen meter readings.
    NISHITA_JAX_CACHE=0 turns it off; NISHITA_JAX_CACHE=DIR puts it elsewhere."""
    where = os.environ.get("NISHITA_JAX_CACHE", "")
    if where == "0":
        return
    if not where:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        where = os.path.join(base, "nishita-jax", "jax")
    try:
        os.makedirs(where, exist_ok=True)
        # a folder that exists but cannot be written (a read-only home, another user's cache):
        # JAX would warn on every kernel; run without the cache instead
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError:
        return
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)


def main(argv: Sequence[str] | None = None) -> int:
    global _T_MAIN
    _T_MAIN = time.perf_counter()
    _STARTED[:] = [_process_age() if argv is None else 0.0]  # a caller in Python: its own start is not ours
    argv = list(sys.argv[1:] if argv is None else argv)
    enable_float64()
    if argv[:1] == ["bench"]:
        # argparse's REMAINDER drops options such as --quick that follow a
        # subcommand, so the bench's own parser gets them untouched
        return _bench_main(argv[1:])
    parser = _parser()
    args = parser.parse_args(argv)
    if getattr(args, "samples", None) is not None and not 1 <= args.samples <= MAX_SAMPLES:
        parser.error(f"--samples must be in 1-{MAX_SAMPLES} (as [camera] samples)")
    if args.command != "check":
        _enable_compilation_cache()
    show_progress(True)  # for this command only: a caller in Python stays silent after it
    try:
        if args.command in ("solve", "fit", "render"):
            start_distributed()
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"nishita-jax: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except MemoryError:  # the job did not fit after all: memory its estimate cannot see (ulimit -v, other jobs)
        print("nishita-jax: error: out of memory while the job ran (nothing was written; `nishita-jax check` gives its "
              "estimate): give a larger [mesh] width, fewer sensors or grid points, or more memory", file=sys.stderr)
        return 2
    except OSError as exc:  # the input was fine; reading or writing failed (disk full, permissions)
        print(f"nishita-jax: error: {exc}", file=sys.stderr)
        return 1
    except Exception:  # an InternalError, or anything else: a bug
        traceback.print_exc()
        print(f"nishita-jax: internal error: this is a bug in nishita-jax {__version__}; please report it with the traceback above",
              file=sys.stderr)
        return 1
    finally:
        show_progress(False)


def run() -> None:
    """The console script: `main`, then an exit that skips the interpreter's teardown.

    Freeing JAX's and XLA's objects one by one after the atexit handlers took 0.45-0.6 s of
    every command here (a bare ``import jax`` and one jitted sum: 0.46 s), a sixth of a cold
    `solve`.  Every output is written and closed inside `main` (`outputs.Outputs`); the
    atexit handlers (jax.distributed's shutdown, logging) still run, and the streams are
    flushed, before the process ends.  Under a profiler or tracer (``python -m cProfile``, which
    writes its figures after the module returns) the exit is the ordinary one."""
    code = main()
    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can reach it
            code = code or 1
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
