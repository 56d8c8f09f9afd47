"""The same luminaire as IES (cd) and as EULUMDAT (cd/klm, 2400 lm) in the computer room: python docs/photometry/ldt_vs_ies.py"""
import pathlib, sys, tempfile
import numpy as np
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "tests"))
import nishita_jax as nj
nj.enable_float64()
from test_ldt import ldt_text, ies_of, _room_with
from nishita_jax.pipeline import solve_scene
d = pathlib.Path(tempfile.mkdtemp())
(d / "lamp.ldt").write_text(ldt_text(0, flux=2400.0)); (d / "lamp.ies").write_text(ies_of(0, 2.4))
a, b = (solve_scene(_room_with(d, k, f"lamp.{k}")) for k in ("ldt", "ies"))
r = np.abs(a.target_total / b.target_total - 1)
print("targets", len(r), "max |LDT/IES - 1| total %.2e direct %.2e" % (r.max(), np.nanmax(np.abs(a.target_direct[b.target_direct > 0] / b.target_direct[b.target_direct > 0] - 1))))
