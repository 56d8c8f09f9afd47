"""ies2rad and a type C table about the 90-270 plane: the export before and after (rtrace -ab 0, black room).

    git archive 0b8f306 nishita_jax | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old python docs/photometry/ies2rad_90_270.py    # before: RMS 0.23, worst -0.51
    python docs/photometry/ies2rad_90_270.py                        # after: 1e-4
"""
import pathlib, sys, tempfile
import numpy as np
sys.path.insert(1, str(pathlib.Path(__file__).resolve().parents[2] / "tests"))
import nishita_jax as nj
nj.enable_float64()
from test_ldt import intensity, GAMMA, C_STEP
from nishita_jax.scenefile import scene_from_dict
from nishita_jax.export import export_radiance, run_radiance
d = pathlib.Path(tempfile.mkdtemp())
h = np.arange(90.0, 271.0, C_STEP)
rows = [" ".join(repr(float(v)) for v in intensity(c, GAMMA, 3) * 2.4) for c in h]
(d / "lamp.ies").write_text("\n".join(["IESNA:LM-63-2002", "TILT=NONE", f"1 2400 1 {len(GAMMA)} {len(h)} 1 2 0 0 0", "1 1 30",
    " ".join(f"{g:g}" for g in GAMMA), " ".join(f"{c:g}" for c in h), *rows]) + "\n")
rng = np.random.default_rng(3)
pts = rng.uniform([0.3, 0.3, 0.0], [3.7, 2.7, 0.9], size=(40, 3))
scene = scene_from_dict({"materials": {"black": 0.0}, "room": {"min": [0, 0, 0], "max": [4, 3, 3], "material": "black"},
    "light": [{"type": "point", "position": [2.0, 1.5, 2.5], "ies": str(d / "lamp.ies"), "aim": [0.3, -0.2, -1], "c0": [0, 1, 0.1]}],
    "sensor": [{"name": f"s{k}", "position": p.tolist(), "normal": [0, 0, 1]} for k, p in enumerate(pts)]})
out = d / "rad"; out.mkdir(); export_radiance(scene, out)
lux, _ = run_radiance(out, ab=0)
exact = scene.lights[0].illuminance(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
r = lux / exact - 1
print(nj.__file__, "points", len(r), "Radiance/nishita - 1: RMS %.4f, worst %.4f" % (np.sqrt(np.mean(r**2)), r[np.argmax(np.abs(r))]))
