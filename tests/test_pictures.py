"""Tests of nishita_jax.pictures: tone mapping, false colour, panels, image files."""

from __future__ import annotations

import json
import os

import numpy as np
import OpenImageIO as oiio
import pytest
from helpers import unchecked
from hypothesis import given
from hypothesis import strategies as st

from nishita_jax.errors import ArgumentError, UsageError
from nishita_jax import pictures as P
from nishita_jax.render import Picture


def make_picture(view="luminance", h=20, w=30, unshadowed=True):
    y, x = np.mgrid[0:h, 0:w]
    direct = 50.0 + 10.0 * x + 3.0 * y
    indirect = 20.0 + 0.5 * x
    total = direct + indirect
    fields = dict(
        luminance=0.5 * total / np.pi,
        illuminance=total,
        direct=direct,
        indirect=indirect,
        face_id=(x // 10).astype(np.int64) - (y == 0),
        depth=1.0 + 0.01 * x,
        unshadowed=1.3 * total if unshadowed else None,
    )
    rgb, scale = P.compose(fields, view)
    meta = {"scene": "test room", "camera": {"eye": [1.0, 2.0, 3.0], "fov": 60.0}, "view": view, "scale": scale}
    return Picture(rgb=rgb, view=view, metadata=meta, **fields)


# ---------------------------------------------------------------------------
# colour


def test_colour_table_is_viridis():
    from matplotlib import colormaps

    lut = colormaps["viridis"](np.arange(256))[:, :3]
    np.testing.assert_allclose(P.colour_map(np.arange(256) / 255.0), lut, atol=7e-3)
    np.testing.assert_allclose(P.colour_map(np.array([-1.0, 0.0, 1.0, 2.0])), P.VIRIDIS[[0, 0, -1, -1]])


def test_colour_map_is_perceptually_ordered():
    # lightness (Rec. 709 luma as a proxy) increases monotonically along the map
    luma = P.srgb_encode(P.colour_map(np.linspace(0, 1, 200))) @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(luma) > 0)


def test_srgb_encoding():
    np.testing.assert_allclose(P.srgb_encode(np.array([0.0, 1.0, 0.5, 0.0031308, 0.18])), [0.0, 1.0, 0.735356983, 0.04045, 0.461356129], rtol=0, atol=1e-5)
    c = np.linspace(0, 1, 5001)
    assert np.all(np.diff(P.srgb_encode(c)) > 0)


# ---------------------------------------------------------------------------
# tone mapping


def test_tonemap_maps_the_log_average_to_mid_grey():
    rng = np.random.default_rng(3)
    lum = np.exp(rng.normal(2.0, 1.0, (40, 50)))
    lum[0, 0] = 0.0  # unlit pixels take no part in the exposure
    rgb = P.tonemap(lum)
    assert rgb.shape == (40, 50, 3) and np.all(rgb[..., 0] == rgb[..., 2])
    assert rgb[0, 0, 0] == 0.0
    lit = lum[lum > 0]
    avg = np.exp(np.mean(np.log(lit)))
    white = max(np.percentile(0.18 * lit / avg, 99.5), 1.0)
    ls = 0.18 * lum / avg
    np.testing.assert_allclose(rgb[..., 1], P.srgb_encode(ls * (1 + ls / white**2) / (1 + ls)), rtol=1e-12)
    # a pixel at the log-average comes out mid-grey
    probe = lum.copy()
    probe[1, 1] = avg
    avg2 = np.exp(np.mean(np.log(probe[probe > 0])))
    x = 0.18 * avg / avg2
    white2 = max(np.percentile(0.18 * probe[probe > 0] / avg2, 99.5), 1.0)
    np.testing.assert_allclose(P.tonemap(probe)[1, 1, 0], P.srgb_encode(x * (1 + x / white2**2) / (1 + x)), rtol=1e-12)
    assert abs(P.tonemap(probe)[1, 1, 0] - P.srgb_encode(0.18 / 1.18)) < 0.01


@given(st.floats(1e-6, 1e6), st.integers(0, 2**31 - 1))
def test_tonemap_is_exposure_invariant_and_monotone(factor, seed):
    rng = np.random.default_rng(seed)
    lum = np.exp(rng.normal(0.0, 2.0, (12, 16)))
    a = P.tonemap(lum)
    b = P.tonemap(factor * lum)
    np.testing.assert_allclose(a, b, atol=1e-9)
    order = np.argsort(lum.ravel())
    assert np.all(np.diff(a[..., 0].ravel()[order]) >= -1e-15)
    assert a.min() >= 0.0 and a.max() <= 1.0


def test_tonemap_edge_cases():
    assert np.all(P.tonemap(np.zeros((3, 4))) == 0.0)
    with pytest.raises(ArgumentError, match="NaN"):
        P.tonemap(np.array([[1.0, np.nan]]))
    with pytest.raises(ArgumentError, match="non-negative"):
        P.tonemap(np.array([[1.0, -1.0]]))


# ---------------------------------------------------------------------------
# false colour


def test_false_colour_places_values_on_the_scale():
    e = np.array([[10.0, 1000.0, 100.0, 1.0, 1e5, 0.0]])
    rgb = P.false_colour(e, vmin=10.0, vmax=1000.0, log=True, legend=False)
    np.testing.assert_allclose(rgb[0], P.colour_map(np.array([0.0, 1.0, 0.5, 0.0, 1.0, 0.0])), atol=1e-15)
    lin = P.false_colour(e, vmin=0.0, vmax=1000.0, legend=False)
    np.testing.assert_allclose(lin[0], P.colour_map(np.array([0.01, 1.0, 0.1, 0.001, 1.0, 0.0])), atol=1e-15)


def test_false_colour_legend_is_appended_and_labelled():
    e = np.outer(np.ones(120), np.linspace(0, 500, 160))
    rgb = P.false_colour(e, vmin=0.0, vmax=500.0)
    assert rgb.shape[0] == 120 and rgb.shape[1] > 160 + 30
    np.testing.assert_allclose(rgb[:, :160], P.colour_map(e / 500.0))
    legend = rgb[:, 160:]
    # the colour bar runs from the top colour of the map down to the bottom one ...
    bar = legend[:, legend.shape[1] // 8]
    colours = bar[np.ptp(bar, axis=1) > 0.05]  # coloured, not the grey background or text
    np.testing.assert_allclose(colours[0], P.VIRIDIS[-1], atol=0.03)
    np.testing.assert_allclose(colours[-1], P.VIRIDIS[0], atol=0.03)
    # ... and white-ish text (levels and the unit) sits beside it
    assert np.sum(legend[:, legend.shape[1] // 3 :].min(axis=-1) > 0.6) > 50


def test_isolux_lines_mark_level_changes():
    e = np.outer(np.ones(5), np.arange(0.0, 100.0, 4.0))  # levels of a 0..100 linear scale: every 20 lux
    plain = P.false_colour(e, vmin=0.0, vmax=100.0, legend=False)
    lines = P.false_colour(e, vmin=0.0, vmax=100.0, legend=False, isolux=True)
    changed = np.any(lines != plain, axis=-1)
    cols = np.flatnonzero(changed.any(axis=0))
    band = np.searchsorted(P.scale_levels(0.0, 100.0, False), e[0], side="right")
    np.testing.assert_array_equal(cols, np.flatnonzero(band[1:] != band[:-1]))
    assert changed[:, cols].all()


def test_scale_levels_and_auto_scale():
    np.testing.assert_allclose(P.scale_levels(1.0, 1000.0, True), [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000])
    np.testing.assert_allclose(P.scale_levels(0.01, 1e6, True), 10.0 ** np.arange(-2, 7))
    np.testing.assert_allclose(P.scale_levels(0.0, 500.0, False), np.arange(0, 501, 100))
    np.testing.assert_allclose(P.scale_levels(0.0, 120.0, False), np.arange(0, 121, 20))
    e = np.linspace(3.0, 730.0, 1000)
    vmin, vmax = P.auto_scale(e, log=True)
    assert vmax == 1000.0 and vmin == 5.0  # 99.5th percentile 726 up, 0.5th 6.6 down
    assert P.auto_scale(e, log=False) == (0.0, 1000.0)
    assert P.auto_scale(np.zeros(5), log=True) == (1.0, 10.0)


@pytest.mark.parametrize(
    "kwargs, match", [(dict(vmin=5.0, vmax=5.0), "vmin < vmax"), (dict(vmin=0.0, vmax=10.0, log=True), "vmin > 0"), (dict(vmin=0.0, vmax=np.inf), "finite")]
)
def test_false_colour_refuses_bad_scales(kwargs, match):
    with pytest.raises(ArgumentError, match=match):
        P.false_colour(np.ones((2, 2)), **kwargs)


def test_bitmap_font_is_used_without_an_oiio_font(monkeypatch):
    monkeypatch.setattr(P, "_oiio_has_font", lambda: False)
    img = P._draw_texts(np.zeros((20, 40, 3)), [(1, 2, "10", 16, 1.0)])
    s = P._bitmap_scale(16)
    one = np.kron(P._GLYPHS["1"], np.ones((s, s), dtype=bool))
    zero = np.kron(P._GLYPHS["0"], np.ones((s, s), dtype=bool))
    np.testing.assert_array_equal(img[2 : 2 + 7 * s, 1 : 1 + 5 * s, 0] == 1.0, one)
    np.testing.assert_array_equal(img[2 : 2 + 7 * s, 1 + 6 * s : 1 + 11 * s, 0] == 1.0, zero)
    assert img.sum() == 3 * (one.sum() + zero.sum())
    # a whole legend draws with it too, clipped at the image border without error
    rgb = P.false_colour(np.ones((30, 10)), vmin=1.0, vmax=1e4, log=True)
    assert np.all(np.isfinite(rgb)) and rgb.max() == 1.0


def test_glyph_table_is_complete_for_labels_and_numbers():
    text = "".join(P.PANEL_LABELS) + "0123456789.-+lux"
    assert set(text.lower()) <= set(P._GLYPHS)
    assert all(g.shape == (7, 5) for g in P._GLYPHS.values())


# ---------------------------------------------------------------------------
# panels


def test_panels_share_one_scale():
    h, w = 40, 60
    y, x = np.mgrid[0:h, 0:w]
    total = 10.0 + 20.0 * x
    direct, free, indirect = 0.8 * total, 1.5 * total, 0.2 * total
    for a in (total, direct, free, indirect):
        a[-1, -1] = 333.0  # one probe value in every panel
    rgb = P.panels(total, direct, free, indirect, vmin=5.0, vmax=2000.0)
    gap = max(2, min(h, w) // 60)
    assert rgb.shape[0] == 2 * h + gap and rgb.shape[1] > 2 * w + gap
    tiles = [rgb[r * (h + gap) : r * (h + gap) + h, c * (w + gap) : c * (w + gap) + w] for r in (0, 1) for c in (0, 1)]
    for tile, a in zip(tiles, (total, direct, free, indirect)):
        np.testing.assert_allclose(tile[-1, -1], tiles[0][-1, -1])
        np.testing.assert_allclose(tile[-10:], P.false_colour(a, vmin=5.0, vmax=2000.0, log=True, legend=False)[-10:])
    # the four are different pictures on that scale, and each one is labelled
    assert not np.allclose(tiles[0][-10:-2], tiles[3][-10:-2])
    for tile in tiles:
        assert np.sum(tile[:10, :40].min(axis=-1) > 0.6) > 10
    # automatic scale: taken over all four panels together
    auto = P.panels(total, direct, free, indirect)
    vmin, vmax = P.auto_scale([total, direct, free, indirect], log=True)
    np.testing.assert_allclose(auto[h - 1, w - 1], P.false_colour(np.array([[333.0]]), vmin=vmin, vmax=vmax, log=True, legend=False)[0, 0])
    with unchecked(), pytest.raises(ArgumentError, match="one shape"):
        P.panels(total, direct, free, indirect[:-1])


# ---------------------------------------------------------------------------
# files


def test_exr_round_trip(tmp_path):
    pic = make_picture("illuminance")
    path = tmp_path / "view.exr"
    P.write_image(path, pic)
    buf = oiio.ImageBuf(str(path))
    spec = buf.spec()
    names = list(spec.channelnames)
    assert sorted(names) == sorted(["luminance", "illuminance", "direct", "indirect", "unshadowed", "face_id", "depth"])
    data = buf.get_pixels(oiio.FLOAT)
    assert data.shape == (20, 30, 7)
    for n in names:
        np.testing.assert_array_equal(data[..., names.index(n)], np.asarray(getattr(pic, n), dtype=np.float32))
    assert spec.getattribute("nishita:scene") == "test room"
    assert json.loads(spec.getattribute("nishita:camera")) == pic.metadata["camera"]
    assert json.loads(spec.getattribute("nishita:units"))["luminance"] == "cd/m2"
    assert spec.getattribute("nishita:view") == "illuminance"
    assert os.listdir(tmp_path) == ["view.exr"]


@pytest.mark.parametrize("ext", [".png", ".jpg", ".tif"])
def test_eight_bit_images_are_written_and_readable(tmp_path, ext):
    pic = make_picture("illuminance")
    path = tmp_path / f"view{ext}"
    P.write_image(path, pic)
    buf = oiio.ImageBuf(str(path))
    data = buf.get_pixels(oiio.UINT8)
    assert data.shape == pic.rgb.shape
    expected = np.round(np.clip(pic.rgb, 0, 1) * 255)
    if ext == ".jpg":
        assert np.mean(np.abs(data.astype(float) - expected)) < 4.0
    else:
        np.testing.assert_array_equal(data, expected)
    assert os.listdir(tmp_path) == [f"view{ext}"]


def test_another_view_is_composed_on_write(tmp_path):
    pic = make_picture("luminance")
    P.write_image(tmp_path / "p.png", pic, view="panels")
    data = oiio.ImageBuf(str(tmp_path / "p.png")).get_pixels(oiio.UINT8)
    expected, _ = P.compose(pic, "panels")
    np.testing.assert_array_equal(data, np.round(expected * 255))
    with pytest.raises(ArgumentError, match="unshadowed"):
        P.write_image(tmp_path / "q.png", make_picture("luminance", unshadowed=False), view="panels")
    assert sorted(os.listdir(tmp_path)) == ["p.png"]


def test_unknown_extension_and_failures_leave_nothing(tmp_path, monkeypatch):
    pic = make_picture()
    with pytest.raises(UsageError, match="unknown image extension '.bmpx'"):
        P.write_image(tmp_path / "nowhere" / "x.bmpx", pic)
    with pytest.raises(OSError, match="cannot write"):
        P.write_image(tmp_path / "nowhere" / "x.png", pic)
    (tmp_path / "old.png").write_bytes(b"previous")

    def broken(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken)
    with pytest.raises(OSError, match="disk full"):
        P.write_image(tmp_path / "old.png", pic)
    assert os.listdir(tmp_path) == ["old.png"] and (tmp_path / "old.png").read_bytes() == b"previous"
