"""Measuring in fresh processes: the workers, `spawn`, peak memory and load, which peers are installed.

A worker's precision is its process's: `spawn` sets ``JAX_ENABLE_X64`` for it
(float64, or float32 with ``x64=False``), which JAX reads when imported.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import importlib.util
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InternalError
from ..examples.builders import with_width
from ..export import radiance_env, radiance_options, run_mitsuba, run_radiance
from ..pipeline import Method, evaluate, prepare, render_scene
from ..scene import Scene
from ..scenefile import load_scene
from ..solve import LinearSolve, Series
from .kernels import solve_case
from .metrics import MITSUBA_Y, RADIANCE_Y

__all__ = ["peak_mib", "reset_peak", "load_average", "method_of", "spawn", "worker", "llvm_env", "mitsuba_image_variant",
           "peers_available"]

#: Dr.Jit's LLVM backend needs a libLLVM (16 or newer): the names searched for, newest first
_LLVM_NAMES = ("LLVM", "LLVM-20", "LLVM-19", "LLVM-18", "LLVM-17", "LLVM-16")


def peak_mib() -> float:
    """High-water mark of this process's resident memory since the last `_reset_peak`, MiB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def reset_peak() -> None:
    # Linux: writing 5 to clear_refs resets VmHWM, so that each setting gets its own peak
    with contextlib.suppress(OSError):
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def method_of(spec: str | int, scene: Scene) -> Method:
    """The method a ladder names: "solve", "auto" or a number of bounces."""
    if spec == "solve":
        return LinearSolve()
    if spec == "auto":
        return Series(bounces=None, rtol=scene.solve.tol)
    return Series(bounces=int(spec), rtol=scene.solve.tol)


def _worker_nishita(req: dict, t_start: float) -> dict:
    """Cold then warm: import (timed by the caller's t_start), read, prepare, evaluate every method."""
    t_import = time.perf_counter() - t_start
    reset_peak()
    t0 = time.perf_counter()
    scene = load_scene(req["scene"])
    t_read = time.perf_counter() - t0
    width = req.get("width")
    t0 = time.perf_counter()
    # with the error estimate where asked (the accuracy suite scores it): its coarse pass is timed too
    estimate = bool(req.get("error_estimate", False))
    prepared = prepare(scene, width=width, error_estimate=estimate)
    t_prep = time.perf_counter() - t0
    rows = []
    for spec in req["methods"]:
        t0 = time.perf_counter()
        r = evaluate(prepared, method=method_of(spec, scene))
        t_eval = time.perf_counter() - t0
        rows.append({"method": spec, "eval_cold": t_eval, "lux": r.target_total.tolist(), "bounces": r.bounces,
                     "error": None if r.target_error is None else r.target_error.tolist(),
                     "result": r.result_code, "mesh_points": r.mesh_points, "form_factors": r.operator_kind,
                     "width": float(prepared.mesh.width), "stage_seconds": dict(prepared.seconds)})
    warm_prep = []
    for _ in range(int(req.get("warm", 1))):
        t0 = time.perf_counter()
        again = prepare(scene, width=width, error_estimate=estimate)
        warm_prep.append(time.perf_counter() - t0)
        for row, spec in zip(rows, req["methods"]):
            t0 = time.perf_counter()
            evaluate(again, method=method_of(spec, scene))
            row.setdefault("eval_warm", []).append(time.perf_counter() - t0)
        del again
    for row in rows:
        row["cold"] = t_import + t_read + t_prep + row["eval_cold"]
        row["warm"] = min(p + e for p, e in zip(warm_prep, row.get("eval_warm", []))) if warm_prep else None
        row["prepare_cold"], row["prepare_warm"] = t_prep, min(warm_prep) if warm_prep else None
    return {"rows": rows, "import": t_import, "peak_mib": peak_mib(), "x64": bool(jax.config.jax_enable_x64)}


def _worker_radiance(req: dict, t_start: float) -> dict:
    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        values, seconds = run_radiance(req["folder"], **req["settings"])
        times.append(seconds)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_radiance_rays(req: dict, t_start: float) -> dict:
    """rtrace over rays (origin, direction), luminance of what each sees, cd/m²."""
    folder = req["folder"]
    env = radiance_env()
    opts = radiance_options(req["settings"])
    times, lum = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        subprocess.run(["sh", "-c", "oconv scene.rad > scene.oct"], cwd=folder, env=env, check=True, capture_output=True)
        with open(os.path.join(folder, req["rays"])) as fin:
            proc = subprocess.run(["sh", "-c", f"rtrace -h {opts} scene.oct"], cwd=folder, env=env, stdin=fin,
                                  capture_output=True, text=True)
        times.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise InternalError(f"rtrace failed: {proc.stderr[-1000:]}")
        rgb = np.array([[float(x) for x in line.split()[:3]] for line in proc.stdout.splitlines() if line.strip()])
        lum = 179.0 * rgb @ np.array(RADIANCE_Y) if lum is None else lum
    return {"lux": np.asarray(lum).tolist(), "times": times,
            "peak_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0}


def _worker_mitsuba(req: dict, t_start: float) -> dict:
    reset_peak()
    times, lux = [], None
    for _ in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()  # the first call also imports mitsuba and sets the variant
        values, _ = run_mitsuba(req["xml"], int(req["spp"]), variant=req.get("variant", "scalar_rgb"))
        times.append(time.perf_counter() - t0)
        lux = values if lux is None else lux
    return {"lux": np.asarray(lux).tolist(), "times": times, "peak_mib": peak_mib()}


def _worker_mitsuba_seeds(req: dict, t_start: float) -> dict:
    """One estimate per seed of every point of an exported scene: the samples of a reference."""
    import mitsuba as mi  # optional: only the bench's peers need it

    per_seed, times = [], []
    for seed in req["seeds"]:
        values, seconds = run_mitsuba(req["xml"], int(req["spp"]), variant=req["variant"], seed=int(seed))
        per_seed.append(np.asarray(values).tolist())
        times.append(seconds)
    return {"per_seed": per_seed, "times": times, "mitsuba": mi.__version__, "peak_mib": peak_mib()}


def _worker_mitsuba_image(req: dict, t_start: float) -> dict:
    reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        import mitsuba as mi  # optional, and the import is part of what is timed

        mi.set_variant(req["variant"])
        scene = mi.load_file(req["xml"])
        img = np.asarray(mi.render(scene, spp=int(req["spp"]), seed=rep), dtype=np.float64)
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.save(req["image"], img[..., :3] @ np.array(MITSUBA_Y))
    return {"times": times, "peak_mib": peak_mib()}


def _worker_render(req: dict, t_start: float) -> dict:
    t_import = time.perf_counter() - t_start
    reset_peak()
    times = []
    for rep in range(int(req.get("repeats", 1))):
        t0 = time.perf_counter()
        scene = load_scene(req["scene"])
        if req.get("width") is not None:
            scene = with_width(scene, req["width"])
        pic = render_scene(scene, samples=req.get("samples"))
        times.append(time.perf_counter() - t0)
        if rep == 0:
            np.savez(req["image"], luminance=pic.luminance, illuminance=pic.illuminance, face_id=pic.face_id)
    return {"times": times, "import": t_import, "peak_mib": peak_mib()}


def _worker_w4(req: dict, t_start: float) -> dict:
    """Workload W4 inside one process: prepare once, evaluate once per reflectance set."""
    scene = load_scene(req["scene"])
    t0 = time.perf_counter()
    prepared = prepare(scene, dtype=jnp.float32 if req.get("float32") else None, warm_start=bool(req.get("warm_start")))
    t_prep = time.perf_counter() - t0
    rhos = req["reflectances"]
    times, lux, bounces = [], [], []
    for rho in rhos:
        t0 = time.perf_counter()
        r = evaluate(prepared, reflectance=rho)
        times.append(time.perf_counter() - t0)
        lux.append(r.sensor_total.tolist())
        bounces.append(r.bounces)
    # the reuse must not change the answer: the last set from scratch
    fresh = evaluate(prepare(scene.with_reflectances(rhos[-1])))
    check = float(np.max(np.abs(fresh.sensor_total - np.asarray(lux[-1])) / np.maximum(np.abs(fresh.sensor_total), 1e-300)))
    return {"prepare": t_prep, "times": times, "lux": lux, "check_rel": check, "seconds": dict(prepared.seconds),
            "bounces": bounces, "mesh_points": int(prepared.mesh.n), "form_factors": r.operator_kind}


_WORKERS: dict[str, Callable[[dict, float], dict]] = {
    "nishita": _worker_nishita,
    "radiance": _worker_radiance,
    "radiance_rays": _worker_radiance_rays,
    "mitsuba": _worker_mitsuba,
    "mitsuba_seeds": _worker_mitsuba_seeds,
    "mitsuba_image": _worker_mitsuba_image,
    "render": _worker_render,
    "w4": _worker_w4,
    "solve_case": lambda req, t_start: solve_case(int(req["n"]), req["kind"], req["dtype"]),
}


def worker(kind: str, request: str, response: str, t_start: float) -> None:
    """Entry point of a worker process (see `spawn`)."""
    with open(request) as fh:
        req = json.load(fh)
    out = _WORKERS[kind](req, t_start)
    with open(response, "w") as fh:
        json.dump(out, fh)


def spawn(kind: str, req: dict, *, x64: bool = True, timeout: float = 1800.0, env: dict | None = None) -> dict:
    """Run one measurement in a fresh Python process; its JSON answer.

    The process starts its clock before importing nishita_jax (and with it
    JAX), so that a cold time includes the imports and compilation.
    """
    with tempfile.TemporaryDirectory(prefix="nj-bench-") as tmp:
        rq, rs = os.path.join(tmp, "request.json"), os.path.join(tmp, "response.json")
        with open(rq, "w") as fh:
            json.dump(req, fh)
        code = ("import time; t0 = time.perf_counter(); from nishita_jax.bench.measure import worker; "
                f"worker({kind!r}, {rq!r}, {rs!r}, t0)")
        full_env = {**os.environ, "JAX_ENABLE_X64": "1" if x64 else "0", "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
        full_env.update(env or {})
        try:
            proc = subprocess.run([sys.executable, "-c", code], env=full_env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise InternalError(f"{kind} worker ran past {timeout:.0f} s") from None
        if proc.returncode != 0 or not os.path.exists(rs):
            raise InternalError(f"{kind} worker failed (exit {proc.returncode}): {proc.stderr.strip()[-1500:]}")
        with open(rs) as fh:
            return json.load(fh)


def _libllvm() -> str | None:
    """The libLLVM the loader finds (DRJIT_LIBLLVM_PATH first), or None."""
    given = os.environ.get("DRJIT_LIBLLVM_PATH")
    if given:
        return given
    return next((found for found in (ctypes.util.find_library(n) for n in _LLVM_NAMES) if found), None)


def llvm_env() -> dict[str, str]:
    """The environment that points Dr.Jit at a libLLVM, if one is found."""
    if "DRJIT_LIBLLVM_PATH" in os.environ:
        return {}
    found = _libllvm()
    return {"DRJIT_LIBLLVM_PATH": found} if found else {}


def mitsuba_image_variant() -> str:
    """"llvm_ad_rgb" where a libLLVM is found (faster for pictures), else "scalar_rgb"."""
    return "llvm_ad_rgb" if _libllvm() else "scalar_rgb"


def peers_available() -> dict[str, bool]:
    """Which peers can run here: Radiance (rtrace on PATH or pyradiance) and Mitsuba 3."""
    out = {}
    try:
        radiance_env()
        out["radiance"] = True
    except ImportError:
        out["radiance"] = False
    try:
        out["mitsuba"] = importlib.util.find_spec("mitsuba") is not None
    except (ImportError, ValueError):
        out["mitsuba"] = False
    return out
