"""The camera view with ``supersample = "edges"`` against ``"all"``, in one run (the figures in the README).

    python tools/supersample.py [EXAMPLE ...]     (default: computer-room computer-room-day)

For each example: the seconds of each render (the same solved scene, so only the
pixels differ), the pixels supersampled, and the differences per pixel.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from nishita_jax.examples import example_path
from nishita_jax.pipeline import evaluate, prepare
from nishita_jax.render import render
from nishita_jax.scenefile import load_scene


def compare(name: str) -> None:
    scene = load_scene(example_path(name))
    prepared = prepare(scene, targets=False)
    result = evaluate(prepared)
    rgb = None if result.channels is None else result.channels.mesh_indirect
    pics, seconds = {}, {}
    for mode in ("all", "edges"):
        t0 = time.perf_counter()
        pics[mode] = render(scene, prepared.mesh, result.mesh_indirect, supersample=mode, progress=False, indirect_rgb=rgb)
        seconds[mode] = time.perf_counter() - t0
    a, b = pics["all"], pics["edges"]
    x, y = a.luminance, b.luminance
    rel = np.abs(x - y) / np.maximum(np.maximum(x, y), 1e-3 * x.max())
    bits = np.abs(np.round(a.rgb * 255) - np.round(b.rgb * 255))
    cam = scene.camera
    print(f"{name}: {cam.width} x {cam.height} x {b.metadata['samples']} samples; "
          f"all {seconds['all']:.2f} s ({a.metadata['rays']} rays), edges {seconds['edges']:.2f} s ({b.metadata['rays']} rays, "
          f"{b.metadata['supersampled_pixels']} pixels supersampled, {b.metadata['supersampled_pixels'] / (cam.width * cam.height):.1%}); "
          f"ratio {seconds['edges'] / seconds['all']:.2f}")
    print(f"  luminance: largest difference {rel.max():.2%}, 99th percentile {np.percentile(rel, 99):.3%}, mean {rel.mean():.4%}; "
          f"8-bit picture: largest {bits.max():.0f} levels, pixels that differ {np.mean(bits.max(axis=-1) > 0):.2%}")


if __name__ == "__main__":
    for example in sys.argv[1:] or ["computer-room", "computer-room-day"]:
        compare(example)
