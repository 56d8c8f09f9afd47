"""--devices: the solve spread over devices equals the one-device solve (issue 15).

The sharded runs need several devices, which a test process has not (JAX
fixes its device count at start): they run in a subprocess with
XLA_FLAGS=--xla_force_host_platform_device_count=4, and in two processes
joined by jax.distributed on localhost.  Both skip where this jax has no
shard_map or no CPU collectives (gloo).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import jax
import pytest

from nishita_jax.cli import main
from nishita_jax.devices import device_mesh, parse_devices
from nishita_jax.errors import UsageError

from helpers import fit_room_toml

TESTS = os.path.dirname(os.path.abspath(__file__))

needs_shard_map = pytest.mark.skipif(not hasattr(jax, "shard_map"), reason="this jax has no jax.shard_map")
needs_gloo = pytest.mark.skipif(not hasattr(jax.config, "jax_cpu_collectives_implementation"),
                                reason="this jax has no CPU collectives (gloo) for jax.distributed")

#: float64: the sharded product sums each row as one device does; what is left is rounding
TOL = 1e-12

_FOUR_DEVICES = r"""
import dataclasses, json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np, jax
from helpers import FIT_ROOM_TRUTH, fit_room_toml
from nishita_jax import enable_float64, formfactor, pipeline
enable_float64()
from nishita_jax.batch import solve_batch
from nishita_jax.devices import device_mesh, shard_operator
from nishita_jax.fit import fit
from nishita_jax.nearfield import mesh_positions
from nishita_jax.visibility import Occluders, visibility_matrix
from nishita_jax.scenefile import loads_scene
from nishita_jax.solve import LinearSolve

assert len(jax.devices()) == 4, jax.devices()
scene = loads_scene(fit_room_toml())

def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))

def sharded(prepared, n):
    mesh = device_mesh(n)
    return dataclasses.replace(prepared, operator=shard_operator(prepared.operator, mesh), device_mesh=mesh)

out = {}
one = pipeline.prepare(scene)
x = np.random.default_rng(0).random(one.mesh.n)
four = sharded(one, 4)
out["dense"] = [type(four.operator).__name__, one.mesh.n]
for name, method in (("series", None), ("linear", LinearSolve())):
    r1, r4 = pipeline.evaluate(one, method=method), pipeline.evaluate(four, method=method)
    out[name] = max(rel(r4.target_total, r1.target_total), rel(r4.mesh_total, r1.mesh_total))
out["dense_transpose"] = rel(four.operator.rmatvec(x), one.operator.rmatvec(x))

# the error estimate's two-grid pass wraps the sharded operator
e1 = pipeline.evaluate(pipeline.prepare(scene, error_estimate=True))
e4 = pipeline.evaluate(pipeline.prepare(scene, error_estimate=True, devices=4))
out["error_estimate"] = rel(e4.target_error, e1.target_error)

# 6 members on 4 devices: padded to 8
rho = np.random.default_rng(1).uniform(0.05, 0.9, (6, len(one.material_names)))
out["batch"] = rel(solve_batch(one, rho, devices=4).target_total, solve_batch(one, rho).target_total)

# a fit of 2 steps on the 4 devices (the Jacobian's directions through the sharded product)
readings = pipeline.evaluate(one, reflectance=FIT_ROOM_TRUTH).sensor_total
free = ("wall", "floor", "ceiling", "desk")
f1 = fit(one, free=free, measured=list(readings), max_steps=2)
f4 = fit(four, free=free, measured=list(readings), max_steps=2)
out["fit"] = max(abs(f4.reflectance[m] - f1.reflectance[m]) for m in free)
out["fit_jacobian"] = rel(f4.jacobian, f1.jacobian)

# the tiled operator, shadow bits and all, rows over 3 of the devices (rows padded)
vis = visibility_matrix(Occluders([s.polyhedron for s in scene.solids]), mesh_positions(one.mesh), one.mesh.normals,
                        length_scale=scene.length_scale)
assert not vis.all_visible
tiled1 = dataclasses.replace(one, operator=formfactor.mesh_operator(one.mesh, vis, kind="tiled", tile=16))
tiled3 = sharded(tiled1, 3)
out["tiled"] = [type(tiled3.operator).__name__, tiled1.operator.kind]
r1, r3 = pipeline.evaluate(tiled1), pipeline.evaluate(tiled3)
out["tiled_series"] = max(rel(r3.target_total, r1.target_total), rel(r3.mesh_total, r1.mesh_total))
out["tiled_transpose"] = rel(tiled3.operator.rmatvec(x), tiled1.operator.rmatvec(x))

# the hierarchical links, by their rows over 3 of the devices
links1 = pipeline.prepare(loads_scene(fit_room_toml().replace("width = 0.5", 'width = 0.5\nlinks = "hierarchical"')))
links3 = sharded(links1, 3)
out["links"] = [type(links3.operator).__name__, links1.operator.kind]
r1, r3 = pipeline.evaluate(links1), pipeline.evaluate(links3)
out["links_series"] = max(rel(r3.target_total, r1.target_total), rel(r3.mesh_total, r1.mesh_total))
out["links_transpose"] = rel(links3.operator.rmatvec(x), links1.operator.rmatvec(x))
print(json.dumps(out))
"""


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COORDINATOR")}
    env.update(JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu", **extra)
    return env


@needs_shard_map
def test_four_host_devices_equal_one():
    proc = subprocess.run([sys.executable, "-c", _FOUR_DEVICES, TESTS], capture_output=True, text=True, timeout=300,
                          env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=4"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out.pop("dense")[0] == "ShardedDense"
    assert out.pop("tiled") == ["ShardedTiled", "tiled"]
    assert out.pop("links") == ["ShardedLinks", "hierarchical"]
    for name, err in out.items():
        assert err <= TOL, (name, err)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _solve(scene: str, csv: str, env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nishita_jax.cli", "solve", scene, "--devices", "all", "--csv", csv],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@needs_shard_map
@needs_gloo
def test_two_processes_give_the_same_csv(tmp_path):
    scene = tmp_path / "room.toml"
    scene.write_text(fit_room_toml().replace("width = 0.5", "width = 1.0"))  # small: three processes share 2 cores
    cache = str(tmp_path / "cache")
    alone = _solve(str(scene), str(tmp_path / "one.csv"), _env(NISHITA_JAX_CACHE=cache))
    address = f"127.0.0.1:{_free_port()}"
    procs = [_solve(str(scene), str(tmp_path / f"rank{k}.csv"),
                    _env(NISHITA_JAX_CACHE=cache, JAX_COORDINATOR_ADDRESS=address, JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(k)))
             for k in range(2)]
    for p in (alone, *procs):
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-3000:]
    # every process solved over both; process 0 alone wrote
    assert not (tmp_path / "rank1.csv").exists()
    assert (tmp_path / "rank0.csv").read_text() == (tmp_path / "one.csv").read_text()


def test_devices_refused_beyond_those_there_are(capsys):
    n = len(jax.devices())
    with pytest.raises(UsageError, match=f"only {n} cpu device"):
        device_mesh(n + 1)
    assert device_mesh(1) is None and device_mesh("all" if n == 1 else 1) is None
    for bad in ("0", "-2", "two", "1.5"):
        with pytest.raises(UsageError, match="--devices"):
            parse_devices(bad)
    # refused before the scene is read or meshed: one line, exit 2
    assert main(["solve", "--example", "empty-room", "--devices", str(n + 1), "--csv", os.devnull]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"nishita-jax: error: --devices {n + 1}: only {n}")
