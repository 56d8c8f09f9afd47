"""The LM-63-2019 bug, measured (issue 16): the computer room, linear solve, lit by two
downlights whose file is the shipped downlight.ies relabelled as LM-63-2019 from an
accredited laboratory (file-generation type 1.10000).  Saves (direct, total) per target.

    git archive 0b8f306 nishita_jax | tar -x -C /tmp/old      # the code before the fix
    PYTHONPATH=/tmp/old python docs/photometry/lm63_2019.py old.npy
    python docs/photometry/lm63_2019.py new.npy
    python -c "import numpy as n; o, m = n.load('old.npy'), n.load('new.npy'); k = m > 0; print((o[k] / m[k]).min(), (o[k] / m[k]).max())"

Result (see README, "LM-63-2019"): old / new = 1.1 at every lit target, direct and
total; the luminaire's flux 911.3 lm instead of 828.5 lm; ies2rad was given -m 1.1.
"""
import os, re, sys, tempfile
import numpy as np
import nishita_jax as nj
from nishita_jax.examples import example_path
from nishita_jax.scenefile import load_scene
from nishita_jax.pipeline import solve_scene
from nishita_jax.export import export_radiance

nj.enable_float64()
d = tempfile.mkdtemp()
ies = open(os.path.join(os.path.dirname(example_path("computer-room")), "downlight.ies"), encoding="latin-1").read().replace("IESNA:LM-63-2002", "IES:LM-63-2019", 1)
lines = ies.splitlines()
k = next(i for i, l in enumerate(lines) if l.startswith("TILT")) + 2
f = lines[k].split(); f[1] = "1.10000"; lines[k] = " ".join(f)
open(os.path.join(d, "lab.ies"), "w").write("\n".join(lines) + "\n")
text = open(example_path("computer-room")).read()
lights = '[[light]]\ntype = "point"\nposition = [2.6, 3.0, 2.75]\nies = "lab.ies"\n\n[[light]]\ntype = "point"\nposition = [5.4, 3.0, 2.75]\nies = "lab.ies"\n\n'
text = text.replace(chr(109)+"ethod = \"series\"", chr(109)+"ethod = \"solve\""); text = re.sub(r'(\[\[light\]\]\n(?:.+\n)+\n)+', lights, text, count=1)
open(os.path.join(d, "room.toml"), "w").write(text)
scene = load_scene(os.path.join(d, "room.toml"))
r = solve_scene(scene)
out = os.path.join(d, "rad"); os.mkdir(out); export_radiance(scene, out)
m = re.search(r"-m (\S+)", open(os.path.join(out, "run.sh")).read()).group(1)
np.save(sys.argv[1], np.stack([r.target_direct, r.target_total]))
print(nj.__file__, "scale", scene.lights[0].scale, "ies2rad -m", m, "flux", round(scene.lights[0].flux(), 3))
