"""The command line: ``nishita-jax check|solve|render|fit SCENE``.

Every command validates the whole scene first; a refused scene (or any other
bad input) prints one line ``nishita-jax: error: <what>`` on stderr, exits
with status 2 and writes no file.  Output files are written to a temporary
name beside the target and renamed into place once complete, so a failure
never leaves a half-written or truncated file behind.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
import traceback
from importlib import resources
from typing import Iterator, Sequence

from . import __version__
from .errors import InputError, UsageError

__all__ = ["main", "example_path", "example_names"]


def example_names() -> list[str]:
    folder = resources.files("nishita_jax") / "examples"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def example_path(name: str) -> str:
    folder = resources.files("nishita_jax") / "examples"
    path = folder / f"{name}.toml"
    if not path.is_file():
        raise UsageError(f"--example: no shipped scene '{name}' (available: {', '.join(example_names())})")
    return str(path)


@contextlib.contextmanager
def atomic_output(path: str, mode: str = "w") -> Iterator:
    """Yield a file open on a temporary name in the target's folder; rename into place on success."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{path}: the folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
    try:
        with os.fdopen(fd, mode, newline="" if "b" not in mode else None) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _load(args) -> "object":
    from .scenefile import load_scene

    if args.example is not None:
        if args.scene is not None:
            raise UsageError("give either a scene file or --example NAME, not both")
        return load_scene(example_path(args.example))
    if args.scene is None:
        raise UsageError("a scene file (or --example NAME) is required")
    return load_scene(args.scene)


def _check_out_paths(paths: Sequence[tuple[str, str | None]]) -> None:
    """Refuse bad output paths before any work is done."""
    for flag, path in paths:
        if path is None:
            continue
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise UsageError(f"{flag} {path}: the folder {folder} does not exist")
        if os.path.isdir(path):
            raise UsageError(f"{flag} {path}: is a folder")


# ----------------------------------------------------------------------------- commands


def cmd_check(args) -> int:
    from .mesh import build_mesh

    scene = _load(args)
    from .report import describe_scene

    t0 = time.perf_counter()
    mesh = build_mesh(scene)
    print(describe_scene(scene, mesh, seconds=time.perf_counter() - t0))
    return 0


def cmd_solve(args) -> int:
    _check_out_paths([("--csv", args.csv), ("--json", args.json)])
    scene = _load(args)
    from .pipeline import solve_scene
    from .report import solve_summary, write_solve_csv, write_solve_json

    result = solve_scene(scene)
    if args.csv:
        with atomic_output(args.csv) as fh:
            write_solve_csv(result, fh)
    if args.json:
        with atomic_output(args.json) as fh:
            write_solve_json(result, fh)
    print(solve_summary(result))
    return 0


def cmd_render(args) -> int:
    from .pictures import check_image_path

    check_image_path(args.output)
    if args.exr is not None and not args.exr.lower().endswith(".exr"):
        raise UsageError(f"--exr {args.exr}: the file name must end in .exr")
    _check_out_paths([("-o", args.output), ("--exr", args.exr)])
    scene = _load(args)
    from .pipeline import render_scene

    picture = render_scene(scene, view=args.view, samples=args.samples, isolux=args.isolux)
    from .pictures import write_image

    write_image(args.output, picture, args.view)
    if args.exr:
        write_image(args.exr, picture, args.view)
    print(f"wrote {args.output}" + (f" and {args.exr}" if args.exr else "") + f" ({picture.rgb.shape[1]} x {picture.rgb.shape[0]}, view {args.view})")
    return 0


def cmd_fit(args) -> int:
    _check_out_paths([("--json", args.json)])
    scene = _load(args)
    from .fit import fit_scene
    from .report import fit_summary, write_fit_json

    result = fit_scene(scene)
    if args.json:
        with atomic_output(args.json) as fh:
            write_fit_json(result, fh)
    print(fit_summary(result))
    return 0


def cmd_export(args) -> int:
    if args.radiance is None and args.mitsuba is None:
        raise UsageError("export needs --radiance DIR and/or --mitsuba FILE")
    from .export import cmd_export as export

    return export(args)


def cmd_bench(args) -> int:
    from .bench import main as bench

    return bench(args.rest)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nishita-jax",
        description="Exact direct illuminance with soft shadows plus diffuse interreflection (Nishita & Nakamae 1985).",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scene_args(q: argparse.ArgumentParser) -> None:
        q.add_argument("scene", nargs="?", help="the scene file (TOML)")
        q.add_argument("--example", metavar="NAME", help=f"a shipped scene instead of a file ({', '.join(example_names())})")

    q = sub.add_parser("check", help="validate a scene and print what it holds and its mesh")
    scene_args(q)
    q.set_defaults(func=cmd_check)

    q = sub.add_parser("solve", help="direct and indirect illuminance at the sensors and grids")
    scene_args(q)
    q.add_argument("--csv", metavar="FILE", help="one row per sensor and grid point")
    q.add_argument("--json", metavar="FILE", help="summary: mesh points, bounces, seconds per stage, grid statistics")
    q.set_defaults(func=cmd_solve)

    q = sub.add_parser("render", help="draw the camera's view")
    scene_args(q)
    q.add_argument("-o", "--output", required=True, metavar="IMAGE", help="PNG, JPEG, TIFF or EXR; the format follows the extension")
    q.add_argument("--exr", metavar="FILE", help="also write the physical values (cd/m², lux, face id, depth) as EXR")
    q.add_argument("--view", choices=("luminance", "illuminance", "panels"), default="luminance")
    q.add_argument("--samples", type=int, metavar="N", help="samples per pixel (default: the scene's [camera] samples)")
    q.add_argument("--isolux", action="store_true", help="draw isolux lines on the illuminance and panels views")
    q.set_defaults(func=cmd_render)

    q = sub.add_parser("fit", help="fit the free reflectances to the sensors' measured values")
    scene_args(q)
    q.add_argument("--json", metavar="FILE", help="fitted reflectances, standard errors, residuals, seconds")
    q.set_defaults(func=cmd_fit)

    q = sub.add_parser("export", help="write the scene for Radiance and/or Mitsuba 3, for a second opinion")
    scene_args(q)
    q.add_argument("--radiance", metavar="DIR", help="a Radiance scene, rtrace -I input and run.sh")
    q.add_argument("--mitsuba", metavar="FILE", help="a Mitsuba 3 XML scene (FILE.xml) with one sensor per point")
    q.set_defaults(func=cmd_export)

    q = sub.add_parser("bench", help="benchmarks: time against error (python -m nishita_jax.bench --help)", add_help=False)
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
    except OSError:
        return  # a read-only home: run without the cache
    import jax

    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:
        # argparse's REMAINDER drops options such as --quick that follow a
        # subcommand, so the bench's own parser gets them untouched
        from .bench import main as bench

        return int(bench(argv[1:]) or 0)
    parser = _parser()
    args = parser.parse_args(argv)
    if getattr(args, "samples", None) is not None and args.samples < 1:
        parser.error("--samples must be at least 1")
    if args.command != "check":
        _enable_compilation_cache()
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"nishita-jax: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except OSError as exc:  # the input was fine; reading or writing failed (disk full, permissions)
        print(f"nishita-jax: error: {exc}", file=sys.stderr)
        return 1
    except Exception:  # an InternalError, or anything else: a bug
        traceback.print_exc()
        print(f"nishita-jax: internal error: this is a bug in nishita-jax {__version__}; please report it with the traceback above",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
