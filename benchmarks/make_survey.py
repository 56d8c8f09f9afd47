"""Re-make nishita_jax/examples/computer-room-survey.toml: a lux-meter survey of the computer room.

The night computer room (computer-room.toml) with 40 sensors whose `measured`
readings are made by nishita-jax itself at known ("true") reflectances, at the
scene's own settings (default mesh width, auto bounces), times (1 + 0.02 N(0, 1))
with a fixed seed: a meter with 2 % error.  The five materials under [fit]
free are written with deliberately wrong [materials] values: the starting guess
of `nishita-jax fit`.

    python benchmarks/make_survey.py [--out PATH]
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tomllib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "nishita_jax", "examples")
SOURCE = os.path.join(EXAMPLES, "computer-room.toml")
TARGET = os.path.join(EXAMPLES, "computer-room-survey.toml")

SEED = 1985
NOISE = 0.02
#: the reflectances the readings are made with
TRUTH = {"wall": 0.62, "floor": 0.22, "ceiling": 0.83, "desk": 0.48, "bookcase": 0.31}
#: what the survey file says: the starting guess
GUESS = {"wall": 0.5, "floor": 0.35, "ceiling": 0.7, "desk": 0.35, "bookcase": 0.45}

#: sensors added to the 32 of computer-room.toml: vertical and downward-facing
#: meter positions, so that the bookcases, the desks and the floor are seen
EXTRA_SENSORS = [
    ("above desk-12 facing down", [4.0, 1.6, 1.6], [0, 0, -1]),
    ("above desk-22 facing down", [4.0, 3.8, 1.6], [0, 0, -1]),
    ("aisle at 0.8 m facing down", [4.0, 2.7, 0.8], [0, 0, -1]),
    ("west aisle at 0.8 m facing down", [0.5, 3.0, 0.8], [0, 0, -1]),
    ("facing bookcase-1 at 1.2 m", [1.5, 4.6, 1.2], [0, 1, 0]),
    ("facing bookcase-2 at 1.0 m", [6.5, 4.6, 1.0], [0, 1, 0]),
    ("floor in front of bookcase-1", [1.5, 5.0, 0.0], [0, 0, 1]),
    ("at 2 m facing up", [4.0, 1.0, 2.0], [0, 0, 1]),
]


def _sensor_table(name: str, position, normal, measured: float) -> str:
    pos = ", ".join(repr(float(x)) for x in position)
    nrm = ", ".join(repr(float(x)) for x in normal)
    return f'[[sensor]]\nname = "{name}"\nposition = [{pos}]\nnormal = [{nrm}]\nmeasured = {float(measured)!r}\n'


def survey_text(readings: dict[str, float], sensors: list[tuple[str, list, list]], source: str) -> str:
    """The survey TOML: the source room without its sensors, with wrong materials, 40 read sensors and [fit]."""
    text = source
    text = text.replace('name = "computer room (night)"', 'name = "computer room (night), lux-meter survey"', 1)
    truth = ", ".join(f"{k} = {v}" for k, v in TRUTH.items())
    header = (
        "# A survey of the night computer room: 40 lux-meter readings with 2 % meter error,\n"
        f"# made by nishita-jax itself (benchmarks/make_survey.py, seed {SEED}) with the true\n"
        f"# reflectances {truth}.\n"
        "# The [materials] values of the [fit] free materials are deliberately wrong: they\n"
        "# are the starting guess of `nishita-jax fit --example computer-room-survey`.\n"
    )
    text = re.sub(r"^(name = .*\n)", lambda m: m.group(1) + header, text, count=1)
    for key, value in GUESS.items():
        text, n = re.subn(rf"(?m)^{key} = [0-9.]+$", f"{key} = {value}", text, count=1)
        if n != 1:
            raise SystemExit(f"make_survey: no '{key} = ...' line in [materials] of {SOURCE}")
    # drop the source's sensors, keep the rest (grid, camera) in place
    text = re.sub(r"(?ms)^\[\[sensor\]\]\n.*?(?=^\[|\Z)", "", text)
    tables = "".join(_sensor_table(n, p, q, readings[n]) + "\n" for n, p, q in sensors)
    free = ", ".join(f'"{k}"' for k in TRUTH)
    return text.rstrip("\n") + "\n\n" + tables + f"[fit]\nfree = [{free}]\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=TARGET)
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from nishita_jax.pipeline import evaluate, prepare
    from nishita_jax.scene import Sensor
    from nishita_jax.scenefile import load_scene

    with open(SOURCE, "rb") as fh:
        data = tomllib.load(fh)
    sensors = [(s["name"], s["position"], s["normal"]) for s in data["sensor"]] + EXTRA_SENSORS
    if len(sensors) != 40 or len({n for n, _, _ in sensors}) != 40:
        raise SystemExit(f"make_survey: need 40 sensors with distinct names, have {len(sensors)}")
    scene = load_scene(SOURCE)
    scene = scene.with_reflectances(TRUTH)
    import dataclasses

    scene = dataclasses.replace(
        scene,
        sensors=tuple(Sensor(n, np.asarray(p, float), np.asarray(q, float) / np.linalg.norm(q)) for n, p, q in sensors),
    )
    result = evaluate(prepare(scene))
    rng = np.random.default_rng(SEED)
    noisy = result.sensor_total * (1.0 + NOISE * rng.standard_normal(len(sensors)))
    readings = {n: float(round(v, 2)) for (n, _, _), v in zip(sensors, noisy)}
    with open(SOURCE) as fh:
        text = survey_text(readings, sensors, fh.read())
    with open(args.out, "w") as fh:
        fh.write(text)
    print(f"wrote {args.out}: {len(readings)} readings, mean {np.mean(list(readings.values())):.1f} lux")
    return 0


if __name__ == "__main__":
    sys.exit(main())
