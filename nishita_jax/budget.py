"""The size of a job, estimated before any work: refused when it cannot fit, announced when it will take long.

`estimate_job` counts what a command will do from the scene and its mesh
alone (building the mesh is cheap next to everything after it): mesh points
and the pairs between them, sensors and grid points and how many of them
gather from every mesh point, lights times points, pixels times samples, and
the memory of the largest arrays each stage holds at once.  `check_budget`
refuses a job whose memory exceeds the limit (the memory this machine has
free now, or ``--max-memory``) with a `UsageError` that carries the estimate,
so no run is killed for memory half way, and `Job.describe` is what
``nishita-jax check`` prints.

The constants are measured upper bounds of this package's own arrays (bytes
per pair, per ray, ...), not a model of the machine: an estimate is within a
factor of about 3 of the peak, and on the safe side (measured: the empty
room and the computer room, 4 508 and 4 185 points, peak at 512 and 476 MiB
resident against estimates of 1.4 and 1.5 GiB; the hostile list's hull room,
15 984 points and 1.1e7 near pairs, at 3.7 GB tiled against 5.9 GiB; the
2,000 m^2 floor at 1 m with hierarchical links at 2.7 GB against 5.2 GiB).

`Progress` prints one line on stderr for a stage that runs longer than a
couple of seconds, with its rate and the time left; the command line turns
it on (`show_progress`), the Python API stays silent.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import time
import io

from .errors import UsageError

__all__ = [
    "Job",
    "estimate_job",
    "check_budget",
    "parse_bytes",
    "available_memory",
    "Progress",
    "show_progress",
    "format_bytes",
]

#: bytes held per mesh pair while G is built: three n x n float64 arrays when
#: dense (the kernel's output, the near-field copy, G); the bit of v_ij always
_DENSE_PAIR_BYTES = 3 * 8
_BIT_PAIR_BYTES = 1 / 8
#: above this many points the operator is tiled: G is never held, only v_ij
#: and a 16 MiB tile (`formfactor.TILE_BYTES`)
_TILE_BYTES = 16 * 2**20
#: hierarchical links (`hierarchy`): per point, an upper bound on the links,
#: LINKS_PER_POINT * n^0.6: furnished rooms grow about so (open-plan 367, 503 and 727 per
#: point at 2,267, 4,229 and 7,601 points, the 2,000 m^2 floor 744 at 15,474; before the
#: small nodes' member rays 549, 801 and 1,154, computer room 437 at 1,323), an empty room
#: stays near 175; per link its index, column and factor with the traversal's temporaries
_LINKS_PER_POINT = 6.5
_LINKS_EXPONENT = 0.6
_LINK_BYTES = 64
#: links built per second, the shaft test and the rays included (open-plan at 7,601
#: points: 5.5 million in 9.7 s; the floor at 15,474: 11.5 million in 80 s; load about 1
#: on 2 cores, so a loaded machine is slower and this errs long on an idle one)
_LINKS_PER_S = 1e5
#: per (gathering target, mesh point): the float64 row, its visibility and the kernel's copy
_GATHER_PAIR_BYTES = 8 + 1 + 8
#: per (light, point): the per-light float64 value, kept, and the shadow test's temporaries
_LIGHT_POINT_BYTES = 8 + 64
#: per camera ray: origin and direction, and the per-sample fields of the picture twice (with
#: supersample "edges", the centres' fields repeated per sample while the sub-grids' own are filled)
_RAY_BYTES = 2 * 3 * 8 + 2 * 8 * 8
#: the rays shaded at once (`rays.DEFAULT_CHUNK`), each with its hit record
_RAY_CHUNK_BYTES = 256 * 2**20
#: per near pair (mesh points closer than `nearfield.NEAR_FIELD_CELLS` cells,
#: whose factor is exact): the pairs' factors and the linear radiosity's entries
#: on the neighbours (about 3.5 a pair, `linear.linear_operator_near`), and the
#: temporaries of building them.  Measured (2026-12-25): the hostile list's hull
#: room (15 984 points, 1.1e7 near pairs counted, 4.2e7 entries) peaked at
#: 3.9 GB, about 330 bytes a pair, where all its close pairs' linear entries
#: at once had peaked at 11.8 GB; the 2,000 m^2 floor at 1 m (5.7e6 counted)
#: at about 2.4 GB with its hierarchical links.  Near field and linear entries
#: 60 s in the hull room, 9 s on the floor
_NEAR_PAIR_BYTES = 512
_NEAR_PAIRS_PER_S = 2e5
#: the interpreter, JAX and the scene itself
_BASE_BYTES = 400 * 2**20

#: rough speeds on one core, for the time announced (pairs or points per second)
_PAIRS_PER_S = 2e7       # visibility and form factors
_LIGHT_POINTS_PER_S = 2e5  # shadowed direct light, worst kind
_RAYS_PER_S = 2e5
#: the exact near field of one gathering target (`nearfield.gather_exact_pairs`);
#: measured: 20 000 mid-air sensors, 19 s of a 34 s solve
_NEAR_S_PER_TARGET = 1e-3
#: starting JAX and compiling the kernels of a new size (measured: 5-10 s of
#: a cold 4 000-point solve on this 2-core machine)
_START_S = 5.0


@dataclasses.dataclass(frozen=True)
class Job:
    """What one command will do: counts, the peak memory (bytes) and a rough time (s)."""

    command: str
    points: int
    targets: int
    gathering: int
    lights: int
    pixels: int = 0
    samples: int = 0
    dense: bool = True
    near_pairs: int = 0
    hierarchical: bool = False

    @property
    def pairs(self) -> int:
        """Mesh pairs visited: all of them, or the hierarchy's links (an upper bound)."""
        if self.hierarchical:
            return int(_LINKS_PER_POINT * self.points ** (1.0 + _LINKS_EXPONENT))
        return self.points * self.points

    @property
    def light_points(self) -> int:
        return self.lights * (self.points + self.targets)

    @property
    def rays(self) -> int:
        return self.pixels * self.samples

    @property
    def memory(self) -> int:
        """The peak: the largest stage's arrays plus what every stage keeps."""
        n = self.points
        if self.hierarchical:
            operator = _LINK_BYTES * self.pairs
        else:
            operator = _DENSE_PAIR_BYTES * n * n if self.dense else _BIT_PAIR_BYTES * n * n + _TILE_BYTES
        gather = _GATHER_PAIR_BYTES * self.gathering * n
        direct = _LIGHT_POINT_BYTES * self.light_points
        render = _RAY_BYTES * self.rays + (_RAY_CHUNK_BYTES if self.rays else 0)
        return int(_BASE_BYTES + operator + _NEAR_PAIR_BYTES * self.near_pairs + gather + direct + render)

    @property
    def seconds(self) -> float:
        operator = self.pairs / (_LINKS_PER_S if self.hierarchical else _PAIRS_PER_S)
        return (_START_S + operator + self.gathering * self.points / _PAIRS_PER_S + self.gathering * _NEAR_S_PER_TARGET
                + self.near_pairs / _NEAR_PAIRS_PER_S
                + self.light_points / _LIGHT_POINTS_PER_S + self.rays / _RAYS_PER_S)

    def describe(self) -> str:
        """One line: the counts, the memory and the time."""
        pairs = f"{self.pairs:.3g} hierarchical links" if self.hierarchical else f"{self.pairs:.3g} pairs"
        parts = [f"{self.points} mesh points ({pairs}, {self.near_pairs:.3g} near)", f"{self.targets} sensor and grid points ({self.gathering} gather)",
                 f"{self.lights} lights x {self.points + self.targets} points"]
        if self.rays:
            parts.append(f"{self.pixels} pixels x {self.samples} samples")
        return f"{self.command} job: {', '.join(parts)}; memory about {format_bytes(self.memory)}, time about {_seconds(self.seconds)}"


def _seconds(s: float) -> str:
    if s < 60:
        return f"{s:.2g} s"
    if s < 3600:
        return f"{s / 60:.2g} min"
    return f"{s / 3600:.3g} h"


def format_bytes(b: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(b) < 1024 or unit == "TiB":
            return f"{b:.3g} {unit}" if unit != "B" else f"{int(b)} B"
        b /= 1024
    raise AssertionError("unreachable")


def estimate_job(command: str, *, points: int, targets: int, gathering: int, lights: int,
                 pixels: int = 0, samples: int = 0, dense_limit: int | None = None, near_pairs: int = 0,
                 hierarchical: bool = False) -> Job:
    """The `Job` of a command.

    points: mesh points; targets: sensors and grid points, `gathering` of
    them gathering from every mesh point (sensors, and grid points off a face
    or near another surface); pixels and samples of a render.  dense_limit:
    the bytes the dense operator may take (default half the free memory, as
    `formfactor` chooses); hierarchical: the mesh links hierarchically
    (`hierarchy.hierarchical_links`).
    """
    limit = available_memory() // 2 if dense_limit is None else dense_limit
    dense = _DENSE_PAIR_BYTES * points * points <= limit
    return Job(command, int(points), int(targets), int(gathering), int(lights), int(pixels), int(samples), dense, int(near_pairs),
               bool(hierarchical))


def available_memory() -> int:
    """Bytes of memory free for this process now (MemAvailable), or the physical memory."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (OSError, ValueError):
        return 1 << 62


_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9, "gb": 10**9, "t": 10**12, "tb": 10**12,
          "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}


def parse_bytes(text: str, flag: str = "--max-memory") -> int:
    """``4GiB``, ``500 MB``, ``2g``, ``1e9`` as bytes; anything else a `UsageError` naming `flag`."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", text)
    unit = m.group(2).lower() if m else ""
    if m is None or unit not in _UNITS:
        raise UsageError(f"{flag} {text}: not a size (write it as 4GiB, 500MB or a number of bytes)")
    value = float(m.group(1)) * _UNITS[unit]
    if not value >= 1:
        raise UsageError(f"{flag} {text}: must be at least 1 byte")
    return int(min(value, 2**62))


def check_budget(job: Job, max_memory: int | None = None) -> None:
    """Refuse `job` (a `UsageError` with the estimate) when its memory exceeds `max_memory` or the free memory."""
    limit, what = (max_memory, "--max-memory") if max_memory is not None else (available_memory(), "the memory free on this machine")
    if job.memory > limit:
        raise UsageError(f"{job.describe()}: more than {what} ({format_bytes(limit)}); "
                         "use a larger mesh width, fewer points, lights or samples, or a smaller picture")


_SHOW = False


def show_progress(on: bool = True) -> None:
    """Turn the progress lines of long stages on (the command line) or off (the default)."""
    global _SHOW
    _SHOW = bool(on)


class Progress:
    """A stage of `total` steps: ``update(done)`` prints its rate and time left on stderr.

    Silent unless `show_progress` is on (or `show` is True), for the first
    `quiet` seconds, and between lines closer than `every` seconds; `close`
    ends the line.
    """

    def __init__(self, name: str, total: int, *, quiet: float = 2.0, every: float = 1.0, stream: io.TextIOBase | None = None,
                 show: bool | None = None):
        self.name, self.total, self.quiet, self.every = name, max(int(total), 1), quiet, every
        self.show = show
        self.stream = stream if stream is not None else sys.stderr
        self.start = self.last = time.perf_counter()
        self.shown = False

    def update(self, done: int) -> None:
        if not (_SHOW if self.show is None else self.show):
            return
        now = time.perf_counter()
        if now - self.start < self.quiet or now - self.last < self.every:
            return
        self.last = now
        rate = done / (now - self.start)
        left = (self.total - done) / rate if rate > 0 else float("inf")
        eta = _seconds(left) if left != float("inf") else "?"
        self.stream.write(f"\rnishita-jax: {self.name}: {done}/{self.total} ({100 * done / self.total:.0f} %), about {eta} left   ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write(f"\rnishita-jax: {self.name}: done in {_seconds(time.perf_counter() - self.start)}" + " " * 20 + "\n")
            self.stream.flush()
