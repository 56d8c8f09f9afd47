"""EULUMDAT (.ldt) files: symmetries, the table they give, broken files, and the same
luminaire as IES and as LDT in the computer room."""

from __future__ import annotations

import importlib.util
import pathlib
import shutil
import re

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nishita_jax.examples import example_path
from nishita_jax.export import export_mitsuba, export_radiance, run_radiance
from nishita_jax.ies import Photometry, parse_ies
from nishita_jax.ldt import load_ldt, parse_ldt
from nishita_jax.errors import ExportError, IESError, SceneError
from nishita_jax.pipeline import solve_scene
from nishita_jax.scenefile import load_scene, scene_from_dict, scene_to_dict

C_STEP = 15.0
C_ALL = np.arange(0.0, 360.0, C_STEP)  # Mc = 24
GAMMA = np.array([0.0, 10, 25, 40, 55, 70, 85, 90, 120, 150, 180])  # not equidistant: Dg = 0


def intensity(c_deg, g_deg, isym):
    """cd/klm of a made-up luminaire with exactly the symmetry `isym` (and no more)."""
    c, g = np.radians(c_deg), np.radians(g_deg)
    base = 300.0 * np.cos(g / 2) ** 2 + 20.0
    lobe = {0: np.cos(c) + 0.4 * np.sin(c) + 0.2 * np.sin(2 * c + 0.3),
            1: 0.0 * c,
            2: np.cos(c) + 0.3 * np.cos(2 * c),           # even in c: about C0-C180
            3: np.sin(c) + 0.3 * np.cos(2 * c),           # even in c -> 180 - c: about C90-C270
            4: np.cos(2 * c) + 0.2 * np.cos(4 * c)}[isym]  # both
    return base * (1.0 + 0.5 * lobe * np.sin(g) ** 2)


def stored_c(isym):
    """The C angles whose planes an EULUMDAT file of symmetry `isym` stores (the standard's Mc1..Mc2)."""
    mc = len(C_ALL)
    first, last = {0: (1, mc), 1: (1, 1), 2: (1, mc // 2 + 1), 3: (3 * mc // 4 + 1, 3 * mc // 4 + 1 + mc // 2),
                   4: (1, mc // 4 + 1)}[isym]
    return np.array([C_ALL[(k - 1) % mc] for k in range(first, last + 1)])


def ldt_text(isym, *, flux=2400.0, lamps=2, conversion=1.0, lor=81.5, planes=None, fields=None):
    """An EULUMDAT file, one field a line, written from the standard's line list."""
    cs = stored_c(isym)
    values = planes if planes is not None else [intensity(c, g, isym) for c in cs for g in GAMMA]
    f = {"company": "nishita-jax tests", "ityp": "1", "isym": str(isym), "mc": str(len(C_ALL)), "dc": f"{C_STEP:g}",
         "ng": str(len(GAMMA)), "dg": "0", **(fields or {})}
    lines = [f["company"], f["ityp"], f["isym"], f["mc"], f["dc"], f["ng"], f["dg"],
             "report 1", "Synthetic test luminaire", "NJ-1", "test.ldt", "2026-12-24 tests",
             "1200", "300", "80",            # luminaire length, width, height (mm)
             "1100", "250",                  # luminous area length, width
             "10", "11", "12", "13",         # luminous heights at C0, C90, C180, C270
             "95", f"{lor:g}", f"{conversion:g}", "0",
             "1", f"{lamps}", "LED module", f"{flux:g}", "4000 K", "80", "30",
             *[f"{0.5 + 0.05 * k:g}" for k in range(10)],
             *[f"{c:g}" for c in C_ALL], *[f"{g:g}" for g in GAMMA], *[repr(float(v)) for v in values]]
    return "\n".join(lines) + "\n"


def ldt_line(text, first_value_of):
    """1-based line number of the first line whose text is `first_value_of`."""
    return text.split("\n").index(first_value_of) + 1


# ----------------------------------------------------------------------------- the table


@pytest.mark.parametrize("isym", [0, 1, 2, 3, 4])
def test_each_symmetry_gives_the_full_table(isym):
    """Planes written for one symmetry kind give, in every C plane and between them, the luminaire's values."""
    ldt = parse_ldt(ldt_text(isym))
    assert ldt.isym == isym and ldt.planes.shape == (len(stored_c(isym)), len(GAMMA))
    full = intensity(C_ALL[:, None], GAMMA[None, :], isym)
    np.testing.assert_allclose(ldt.full_table(), full, rtol=1e-13)
    # the type C table: at every listed plane and angle, and bilinear between planes (any symmetry)
    ph = ldt.photometry()
    cc, gg = np.meshgrid(C_ALL, GAMMA, indexing="ij")
    np.testing.assert_allclose(ph.candela(gg, cc), full, rtol=1e-13)
    mid = C_ALL + C_STEP / 2
    expect = 0.5 * (full + np.roll(full, -1, axis=0))
    np.testing.assert_allclose(ph.candela(np.broadcast_to(GAMMA, expect.shape), mid[:, None]), expect, rtol=1e-13)
    assert ph.multiplier == pytest.approx(2.4, rel=1e-15)  # 2400 lm, the first set's total, per klm


@settings(max_examples=25, deadline=None)
@given(isym=st.integers(0, 4), seed=st.integers(0, 2**31 - 1))
def test_symmetric_table_is_the_full_one(isym, seed):
    """Random planes for any symmetry: the type C table with its symmetry and the expanded full circle
    (no symmetry) give the same intensity in random directions, and the same flux."""
    rng = np.random.default_rng(seed)
    ldt = parse_ldt(ldt_text(isym, planes=rng.uniform(0, 500, len(stored_c(isym)) * len(GAMMA)).tolist()))
    sym = ldt.photometry()
    full = Photometry(GAMMA, np.append(C_ALL, 360.0), np.vstack([ldt.full_table(), ldt.full_table()[:1]]))
    g, c = rng.uniform(0, 180, 200), rng.uniform(-360, 720, 200)
    np.testing.assert_allclose(sym.candela(g, c), full.candela(g, c), rtol=1e-12, atol=1e-12)
    assert sym.flux() == pytest.approx(full.flux(), rel=1e-12)


def test_record_of_the_file():
    ldt = parse_ldt(ldt_text(2, lor=81.5, conversion=1.25, flux=3000.0, lamps=-1))
    assert ldt.lor == 81.5 and ldt.dff == 95.0 and ldt.luminaire == "Synthetic test luminaire"
    assert ldt.dimensions == (1200.0, 300.0, 80.0) and ldt.luminous_area == (1100.0, 250.0)
    assert ldt.luminous_heights == (10.0, 11.0, 12.0, 13.0) and len(ldt.direct_ratios) == 10
    assert ldt.lamp_sets[0].count == -1 and ldt.lamp_sets[0].watts == 30.0
    ph = ldt.photometry()
    assert ph.multiplier == pytest.approx(1.25 * 3.0, rel=1e-15)  # conversion x klm
    assert (ph.length, ph.width) == (1.1, 0.25) and ph.version == "EULUMDAT"


def test_comma_decimals_and_crlf():
    text = ldt_text(1).replace("\n", "\r\n").replace("81.5", "81,5")
    assert parse_ldt(text).lor == 81.5


# ----------------------------------------------------------------------------- broken files


def _broken():
    good = ldt_text(0)
    lines = good.split("\n")
    first_intensity = len(lines) - 1 - len(C_ALL) * len(GAMMA) + 1
    gamma_line = first_intensity - len(GAMMA)
    return [
        ("", r"empty"),
        (good.replace("\n0\n24\n", "\n7\n24\n", 1), r"line 3: symmetry indicator Isym must be an integer 0-4, got 7"),
        (ldt_text(4, fields={"mc": "18", "dc": "20"}), r"line 4\d: Mc = 18 C planes cannot be split as symmetry 4"),
        ("\n".join(lines[: first_intensity + 5]) + "\n", rf"line {first_intensity + 5}: the file ends before the 264 intensities"),
        (good + "7\n", rf"line {len(lines)}: unexpected data after the intensities"),
        ("\n".join(lines[:28] + ["lots"] + lines[29:]), r"line 29: 'lots' is not a number \(luminous flux of set 1\)"),
        ("\n".join(lines[:gamma_line + 2] + ["5"] + lines[gamma_line + 3:]), rf"line {gamma_line}: the gamma angles must increase"),
        ("\n".join(lines[:first_intensity + 2] + ["-3"] + lines[first_intensity + 3:]), rf"line {first_intensity}: intensities must not be negative"),
        (good.replace("\n81.5\n", "\n181.5\n"), r"line 23: the light output ratio LOR is a percentage in 0-100, got 181.5"),
    ]


@pytest.mark.parametrize("text, match", _broken())
def test_broken_files_name_the_line(text, match):
    with pytest.raises(IESError, match=match):
        parse_ldt(text, source="lamp.ldt")


def test_unreadable_and_through_the_scene(tmp_path):
    with pytest.raises(IESError, match="cannot read EULUMDAT file"):
        load_ldt(tmp_path / "none.ldt")
    (tmp_path / "bad.ldt").write_text(ldt_text(0).replace("\n0\n24\n", "\n7\n24\n", 1))
    light = {"type": "point", "position": [0, 0, 2], "ldt": "bad.ldt"}
    with pytest.raises(SceneError, match=r"light\[0\]\.ldt: bad.ldt: .*line 3: symmetry indicator"):
        scene_from_dict({"light": [light]}, base_dir=str(tmp_path))
    (tmp_path / "ok.ldt").write_text(ldt_text(0))
    for extra, match in (({"ies": "ok.ldt"}, r"light\[0\]\.ldt: give either ies or ldt"),
                         ({"intensity": 5.0}, r"light\[0\]\.intensity: give either intensity or ldt")):
        with pytest.raises(SceneError, match=match):
            scene_from_dict({"light": [{**light, "ldt": "ok.ldt", **extra}]}, base_dir=str(tmp_path))


# ----------------------------------------------------------------------------- the same luminaire as IES and LDT


def ies_of(isym, klm):
    """The luminaire of `ldt_text(isym)` as an LM-63-2002 file in absolute candela (full 0-360 table)."""
    h = np.append(C_ALL, 360.0)
    rows = [intensity(c, GAMMA, isym) * klm for c in h]
    head = ["IESNA:LM-63-2002", "[TEST] same as the LDT", "TILT=NONE", f"1 {klm * 1000:g} 1 {len(GAMMA)} {len(h)} 1 2 0 0 0", "1 1 30"]
    return "\n".join(head + [" ".join(f"{g:g}" for g in GAMMA), " ".join(f"{c:g}" for c in h)]
                     + [" ".join(repr(float(v)) for v in r) for r in rows]) + "\n"


def _room_with(tmp_path, key, name):
    """The computer room lit by two such luminaires, aimed and turned, instead of its ceiling panels."""
    data = scene_to_dict(load_scene(example_path("computer-room")))
    data["light"] = [
        {"type": "point", "position": [2.6, 3.0, 2.75], key: name, "aim": [0.2, -0.1, -1], "c0": [0, 1, 0], "multiplier": 0.9},
        {"type": "point", "position": [5.4, 3.0, 2.75], key: name},
    ]
    return scene_from_dict(data, base_dir=str(tmp_path))


def test_ies_and_ldt_agree_in_the_computer_room(tmp_path):
    """One distribution written as IES (cd) and as LDT (cd/klm and 2400 lm): the same lux at every sensor, 1e-9."""
    (tmp_path / "lamp.ldt").write_text(ldt_text(0, flux=2400.0))
    (tmp_path / "lamp.ies").write_text(ies_of(0, 2.4))
    by_ldt, by_ies = (_room_with(tmp_path, k, f"lamp.{k}") for k in ("ldt", "ies"))
    assert type(by_ldt.lights[0]).__name__ == "LDTPointLight" and by_ldt.lights[0].eulumdat.lor == 81.5
    assert by_ldt.lights[0].flux() == pytest.approx(by_ies.lights[0].flux(), rel=1e-12)
    a, b = solve_scene(by_ldt), solve_scene(by_ies)
    assert len(a.target_total) > 100 and a.target_total.max() > 10.0
    np.testing.assert_allclose(a.target_total, b.target_total, rtol=1e-9, atol=1e-9 * b.target_total.max())
    np.testing.assert_allclose(a.target_direct, b.target_direct, rtol=1e-9, atol=1e-12)
    # the scene round-trips with its ldt key, aim, c0 and multiplier
    again = scene_from_dict(scene_to_dict(by_ldt), base_dir=str(tmp_path))
    for key, value in by_ldt.lights[0].to_dict().items():
        np.testing.assert_allclose(again.lights[0].to_dict()[key], value, rtol=1e-15) if key in ("aim", "c0") else None
    assert again.lights[0].scale == pytest.approx(by_ldt.lights[0].scale, rel=1e-15)
    assert by_ldt.lights[0].to_dict()["ldt"] == "lamp.ldt" and by_ldt.lights[0].to_dict()["multiplier"] == pytest.approx(0.9)


def test_exports(tmp_path):
    """Radiance gets an IES-equivalent file for ies2rad (the same table, multiplier 2.4); Mitsuba refuses clearly."""
    (tmp_path / "lamp.ldt").write_text(ldt_text(3, flux=2400.0))
    scene = _room_with(tmp_path, "ldt", "lamp.ldt")
    out = tmp_path / "rad"
    out.mkdir()
    files = export_radiance(scene, out)
    written = parse_ies((out / "lamp0.ies").read_text())
    ph = scene.lights[0].photometry
    gg, cc = np.meshgrid(GAMMA, np.arange(0.0, 360.0, 7.5), indexing="ij")
    np.testing.assert_allclose(written.factor * written.candela(gg, cc), ph.factor * ph.candela(gg, cc), rtol=1e-14)
    # ies2rad applies the written multiplier itself: -m is the scene's multiplier alone
    run = pathlib.Path(files["run"]).read_text()
    given = [float(m) for m in re.findall(r"ies2rad .*-m (\S+) -o", run)]
    np.testing.assert_allclose(given, [0.9, 1.0], rtol=1e-15)
    with pytest.raises(ExportError, match=r"light\[0\]: Mitsuba 3 has no goniometric \(EULUMDAT\)"):
        export_mitsuba(scene, tmp_path / "m.xml")


@pytest.mark.skipif(not shutil.which("rtrace") and importlib.util.find_spec("pyradiance") is None, reason="Radiance (pyradiance) is not installed")
@pytest.mark.parametrize("isym, kind", [(0, "ldt"), (1, "ldt"), (2, "ldt"), (3, "ldt"), (4, "ldt"), (3, "ies")])
def test_radiance_direct_light_of_an_ldt(tmp_path, isym, kind):
    """rtrace -ab 0 in a black room: ies2rad on the converted file gives the LDT light's own direct lux
    (and an IES file about the 90-270 plane, which ies2rad misreads as it is, written as the full circle)."""
    (tmp_path / "lamp.ldt").write_text(ldt_text(isym, flux=2400.0))
    if kind == "ies":  # the 90-270 half of the table, in absolute candela
        h = np.arange(90.0, 271.0, C_STEP)
        rows = [" ".join(repr(float(v)) for v in intensity(c, GAMMA, isym) * 2.4) for c in h]
        (tmp_path / "lamp.ldt").write_text("\n".join(
            ["IESNA:LM-63-2002", "TILT=NONE", f"1 2400 1 {len(GAMMA)} {len(h)} 1 2 0 0 0", "1 1 30",
             " ".join(f"{g:g}" for g in GAMMA), " ".join(f"{c:g}" for c in h), *rows]) + "\n")
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.3, 0.3, 0.0], [3.7, 2.7, 0.9], size=(10, 3))
    scene = scene_from_dict({
        "materials": {"black": 0.0}, "room": {"min": [0, 0, 0], "max": [4, 3, 3], "material": "black"},
        "light": [{"type": "point", "position": [2.0, 1.5, 2.5], kind: str(tmp_path / "lamp.ldt"), "aim": [0.3, -0.2, -1], "c0": [0, 1, 0.1],
                   "multiplier": 1.3}],
        "sensor": [{"name": f"s{k}", "position": p.tolist(), "normal": [0, 0, 1]} for k, p in enumerate(pts)],
    }, base_dir=str(tmp_path))
    out = tmp_path / "rad"
    out.mkdir()
    export_radiance(scene, out)
    lux, _ = run_radiance(out, ab=0)
    exact = scene.lights[0].illuminance(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)))
    assert exact.min() > 1.0
    np.testing.assert_allclose(lux, exact, rtol=3e-3)


def test_check_prints_the_files_record(tmp_path, capsys):
    """check names each photometric light's file, its version, and what LM-63-2019 and EULUMDAT record."""
    from nishita_jax.cli import main

    (tmp_path / "lamp.ldt").write_text(ldt_text(2, flux=2400.0))
    (tmp_path / "lab.ies").write_text(ies_of(0, 2.4).replace("IESNA:LM-63-2002", "IES:LM-63-2019").replace("\n1 1 30\n", "\n1 1.10000 30\n"))
    (tmp_path / "s.toml").write_text('[[light]]\ntype = "point"\nposition = [0, 0, 2]\nldt = "lamp.ldt"\n'
                                     '[[light]]\ntype = "point"\nposition = [1, 0, 2]\nies = "lab.ies"\nmaintenance_factor = 0.9\n')
    assert main(["check", str(tmp_path / "s.toml")]) == 0
    out = capsys.readouterr().out
    assert "light[0] LDTPointLight: flux" in out and "lamp.ldt (EULUMDAT, LOR 81.5 %, 2400 lm lamps)" in out
    assert "maintenance factor 0.9; lab.ies (LM-63-2019, file-generation type 1.10000: test at an accredited lab)" in out
