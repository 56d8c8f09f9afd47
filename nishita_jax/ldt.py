"""EULUMDAT (``.ldt``) photometric files: the European counterpart of IES LM-63.

A file is read line by line (the format is positional, one field a line):

    1      company / databank            13-15  luminaire length, width, height (mm)
    2      Ityp (1 point, 2 linear, 3 ...)   16-21  luminous area: length, width, heights
    3      Isym, symmetry indicator 0-4             at C0, C90, C180, C270 (mm)
    4-7    Mc, Dc, Ng, Dg                22-25  DFF, LOR (%), conversion factor, tilt
    8-12   report, name, number,         26     n, the number of lamp sets, then per
           file name, date/user                 set: lamps, type, flux (lm), colour,
                                                CRI, watts (6 lines a set)
    then 10 direct ratios, Mc C angles, Ng gamma angles, and the intensities
    in cd/klm for the C planes that the symmetry keeps, Ng values a plane.

Symmetry (Isym) and the planes stored: 0 none (all Mc), 1 about the vertical
axis (one), 2 about the C0-C180 plane (C0-C180), 3 about the C90-C270 plane
(C270-C90 through C0), 4 about both (C0-C90).  `Eulumdat.full_table`
expands them to every C plane of the file; `Eulumdat.photometry` gives the
same distribution as a type C `Photometry` (the IES reader's table, with its
bilinear interpolation and exact flux), the C angle being the horizontal
angle, so that an ``ldt`` light has the ``aim``, ``c0`` and ``multiplier`` of
an ``ies`` one.

Intensity: cd/klm x the conversion factor (line 24) x the first lamp set's
total flux / 1000 (the set the distribution was measured with; a negative
number of lamps, absolute photometry, gives the luminaire's flux there, read
the same way).  The light output ratio (line 23) is already in the cd/klm
values: it is recorded (`Eulumdat.lor`) and not applied again.

Written here rather than with ``eulumdat-py`` (pyldt): that reader turns an
empty or missing number into 0 and a file that ends early into a short table
without a word, and its errors name no line; every error here is an
`IESError` that names the file's line.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ._types import Float, NDArray
from .errors import IESError
from .ies import Photometry

__all__ = ["Eulumdat", "LampSet", "parse_ldt", "load_ldt"]


@dataclasses.dataclass(frozen=True)
class LampSet:
    """One lamp set of the file (lines 26a-26f): `flux` is the set's total (lm)."""

    count: int
    kind: str
    flux: float
    colour: str
    cri: str
    watts: float


@dataclasses.dataclass(frozen=True, eq=False)
class Eulumdat:
    """The fields of an EULUMDAT file.

    c_angles: (Mc,) degrees, gamma_angles: (Ng,) degrees, both as listed;
    planes:   (P, Ng) cd/klm, the planes stored for the symmetry, in file order;
    dimensions in millimetres as in the file; dff and lor in percent.
    """

    company: str
    ityp: int
    isym: int
    c_angles: Float[NDArray, " Mc"]
    gamma_angles: Float[NDArray, " Ng"]
    planes: Float[NDArray, "P Ng"]
    lamp_sets: tuple[LampSet, ...]
    luminaire: str = ""
    dimensions: tuple[float, float, float] = (0.0, 0.0, 0.0)
    luminous_area: tuple[float, float] = (0.0, 0.0)
    luminous_heights: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    dff: float = 100.0
    lor: float = 100.0
    conversion: float = 1.0
    tilt: float = 0.0
    direct_ratios: tuple[float, ...] = ()

    @property
    def flux(self) -> float:
        """Lumens the cd/klm values refer to: the first lamp set's total flux."""
        return float(self.lamp_sets[0].flux)

    def stored_c(self) -> Float[NDArray, " P"]:
        """The C angle of each stored plane (degrees, as listed in the file)."""
        mc = len(self.c_angles)
        first, count = _stored(self.isym, mc)
        return self.c_angles[(first + np.arange(count)) % mc]

    def full_table(self) -> Float[NDArray, "Mc Ng"]:
        """cd/klm in every C plane the file lists, the symmetry undone."""
        stored = np.mod(self.stored_c(), 360.0)
        rows = []
        for c in np.mod(self.c_angles, 360.0):
            source = _mirror(self.isym, float(c))
            hit = np.flatnonzero(np.abs(stored - source) < 1e-6)
            if not len(hit):
                raise IESError(f"C plane {c:g}: its mirror image {source:g} is not among the stored planes")
            rows.append(self.planes[hit[0]])
        return np.array(rows)

    def photometry(self) -> Photometry:
        """The distribution as a type C table; `Photometry.multiplier` is conversion x flux / 1000."""
        c = self.stored_c()
        if self.isym == 0:
            h, t = np.append(c, 360.0), np.vstack([self.planes, self.planes[:1]])
        elif self.isym == 3:  # stored C270..C90 through C0; as the 90..270 half, C -> 180 - C
            h, t = np.mod(180.0 - c, 360.0)[::-1], self.planes[::-1]
        else:
            h, t = c, self.planes
        if self.isym == 1:
            h = np.zeros(1)
        length, width = (x / 1000.0 for x in self.luminous_area)
        first = self.lamp_sets[0]
        keywords = tuple((k, v) for k, v in (("MANUFAC", self.company), ("LUMINAIRE", self.luminaire), ("LAMP", first.kind)) if v)
        return Photometry(
            vertical_angles=self.gamma_angles, horizontal_angles=h, table=t,
            multiplier=self.conversion * self.flux / 1000.0, lamps=abs(first.count),
            lumens_per_lamp=self.flux / max(abs(first.count), 1), input_watts=first.watts,
            width=width if width > 0.0 else length, length=length, height=float(np.mean(self.luminous_heights)) / 1000.0,
            version="EULUMDAT", keywords=keywords,
        )


def _stored(isym: int, mc: int) -> tuple[int, int]:
    """(index of the first stored plane in the C list, number of planes stored)."""
    return {0: (0, mc), 1: (0, 1), 2: (0, mc // 2 + 1), 3: (3 * mc // 4, mc // 2 + 1), 4: (0, mc // 4 + 1)}[isym]


def _mirror(isym: int, c: float) -> float:
    """The stored C angle whose plane is the same as plane c (degrees in [0, 360))."""
    if isym == 1:
        return 0.0
    if isym == 2 and c > 180.0:
        return 360.0 - c
    if isym == 3 and 90.0 < c < 270.0:
        return (180.0 - c) % 360.0
    if isym == 4:
        c = 360.0 - c if c > 180.0 else c
        return 180.0 - c if c > 90.0 else c
    return c


class _Lines:
    """The file's lines, read in order; every error names the line (1-based)."""

    def __init__(self, text: str, source: str):
        self.lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        self.source = source
        self.k = 0

    def err(self, line: int, message: str) -> IESError:
        return IESError(f"{self.source}, line {line}: {message}")

    def text(self, what: str) -> str:
        if self.k >= len(self.lines):
            last = max((k + 1 for k, line in enumerate(self.lines) if line.strip()), default=1)
            raise self.err(last, f"the file ends before the {what}")
        self.k += 1
        return self.lines[self.k - 1].strip()

    def number(self, what: str) -> float:
        raw = self.text(what)
        return self._float(raw, self.k, what)

    def integer(self, what: str, lo: int, hi: int | None = None) -> int:
        x = self.number(what)
        if x != int(x) or x < lo or (hi is not None and x > hi):
            bound = f"{lo}-{hi}" if hi is not None else f"at least {lo}"
            raise self.err(self.k, f"{what} must be an integer {bound}, got {x:g}")
        return int(x)

    def numbers(self, count: int, what: str) -> tuple[list[float], int]:
        """`count` numbers over as many lines as they take; (values, line of the first)."""
        out: list[float] = []
        start = self.k + 1
        while len(out) < count:
            line = self.text(f"{count} {what}")
            for tok in line.replace(";", " ").split():
                out.append(self._float(tok, self.k, what))
        if len(out) > count:
            raise self.err(self.k, f"more numbers than the {count} {what}")
        return out, start

    def _float(self, raw: str, line: int, what: str) -> float:
        try:
            x = float(raw.replace(",", "."))
        except ValueError:
            raise self.err(line, f"{raw!r} is not a number ({what})") from None
        if not np.isfinite(x):
            raise self.err(line, f"{raw!r} is not a finite number ({what})")
        return x

    def check_end(self) -> None:
        rest = [k for k in range(self.k, len(self.lines)) if self.lines[k].strip()]
        if rest:
            raise self.err(rest[0] + 1, "unexpected data after the intensities")


def _lamp_sets(lines: _Lines) -> tuple[LampSet, ...]:
    n = lines.integer("number of lamp sets", 1)
    sets = []
    for s in range(n):
        count = lines.number(f"number of lamps of set {s + 1}")
        if count != int(count) or count == 0:
            raise lines.err(lines.k, f"number of lamps of set {s + 1} must be a non-zero integer, got {count:g}")
        kind = lines.text(f"lamp type of set {s + 1}")
        flux = lines.number(f"luminous flux of set {s + 1}")
        if flux <= 0.0 and s == 0:
            raise lines.err(lines.k, f"the luminous flux of lamp set 1 must be positive, got {flux:g}")
        colour = lines.text(f"colour of set {s + 1}")
        cri = lines.text(f"colour rendering of set {s + 1}")
        sets.append(LampSet(int(count), kind, flux, colour, cri, lines.number(f"wattage of set {s + 1}")))
    return tuple(sets)


def _angles(lines: _Lines, count: int, what: str, top: float) -> Float[NDArray, " n"]:
    values, line = lines.numbers(count, what)
    a = np.array(values)
    if np.any(np.diff(a) <= 0.0) or a[0] < 0.0 or a[-1] > top:
        raise lines.err(line, f"the {what} must increase strictly within 0-{top:g} degrees")
    return a


def _check_planes(lines: _Lines, isym: int, c: NDArray, line: int) -> None:
    """The stored planes must be the ones the symmetry names (C0, C90, C180, C270 where it needs them)."""
    mc = len(c)
    if isym in (2, 3, 4) and mc % (2 if isym == 2 else 4):
        raise lines.err(line, f"Mc = {mc} C planes cannot be split as symmetry {isym} needs")
    first, count = _stored(isym, mc)
    stored = c[(first + np.arange(count)) % mc]
    need = {0: (0.0,), 1: (0.0,), 2: (0.0, 180.0), 3: (270.0, 90.0), 4: (0.0, 90.0)}[isym]
    ends = (stored[0], stored[-1])[: len(need)]
    if c[0] != 0.0 or any(abs(a - b) > 1e-6 for a, b in zip(ends, need)):
        raise lines.err(line, f"symmetry {isym} stores the planes from C{need[0]:g}"
                        + (f" to C{need[-1]:g}" if len(need) > 1 else "") + ": the C angles must start at 0 and place them")


def parse_ldt(text: str, source: str = "<string>") -> Eulumdat:  # long: the file's fields in their order, one statement each
    """Read the text of an EULUMDAT file."""
    if not text.strip():
        raise IESError(f"{source}: the file is empty")
    lines = _Lines(text.lstrip("\ufeff"), source)
    company = lines.text("company")
    ityp = lines.integer("type indicator Ityp", 0, 3)
    isym = lines.integer("symmetry indicator Isym", 0, 4)
    mc = lines.integer("number of C planes Mc", 1)
    lines.number("C-plane step Dc")
    ng = lines.integer("number of gamma angles Ng", 1)
    lines.number("gamma step Dg")
    _, luminaire, _, _, _ = (lines.text(w) for w in ("measurement report", "luminaire name", "luminaire number", "file name", "date and user"))
    dims = tuple(lines.number(w) for w in ("luminaire length", "luminaire width", "luminaire height"))
    area = tuple(lines.number(w) for w in ("luminous length", "luminous width"))
    heights = tuple(lines.number(f"luminous height at C{c}") for c in (0, 90, 180, 270))
    if min(dims + area + heights) < 0.0:
        raise lines.err(lines.k, "the luminaire's dimensions (lines 13-21) must not be negative")
    dff, lor = lines.number("downward flux fraction"), lines.number("light output ratio")
    conversion, tilt = lines.number("conversion factor"), lines.number("tilt")
    for back, name, value in ((3, "the downward flux fraction DFF", dff), (2, "the light output ratio LOR", lor)):
        if not 0.0 <= value <= 100.0:
            raise lines.err(lines.k - back, f"{name} is a percentage in 0-100, got {value:g}")
    if conversion <= 0.0:
        raise lines.err(lines.k - 1, f"the conversion factor must be positive, got {conversion:g}")
    lamp_sets = _lamp_sets(lines)
    ratios, _ = lines.numbers(10, "direct ratios")
    c_line = lines.k + 1
    c = _angles(lines, mc, "C angles", 360.0 - 1e-9)
    _check_planes(lines, isym, c, c_line)
    gamma = _angles(lines, ng, "gamma angles", 180.0)
    count = _stored(isym, mc)[1]
    values, line = lines.numbers(count * ng, f"intensities ({count} planes of {ng})")
    if min(values) < 0.0:
        raise lines.err(line, "intensities must not be negative")
    lines.check_end()
    return Eulumdat(company=company, ityp=ityp, isym=isym, c_angles=c, gamma_angles=gamma,
                    planes=np.array(values).reshape(count, ng), lamp_sets=lamp_sets, luminaire=luminaire,
                    dimensions=dims, luminous_area=area, luminous_heights=heights, dff=dff, lor=lor,
                    conversion=conversion, tilt=tilt, direct_ratios=tuple(ratios))


def load_ldt(path: str | os.PathLike) -> Eulumdat:
    """Read an EULUMDAT file (Latin-1, as the format's writers use)."""
    try:
        with open(path, encoding="latin-1", newline="") as fh:
            text = fh.read()
    except OSError as exc:
        raise IESError(f"cannot read EULUMDAT file {os.fspath(path)!r}: {exc.strerror}") from None
    return parse_ldt(text, source=os.fspath(path))
