"""Tests of anaglyph_caustics.inputs: file loading, the PFM reader, invalid-pixel filling."""

from __future__ import annotations

import struct

import imageio.v3 as iio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from anaglyph_caustics.errors import InputError
from anaglyph_caustics.inputs import fill_invalid, load_cue, load_intensity, read_pfm

# --------------------------------------------------------------------------- helpers


def write_pfm(path, rows_top_to_bottom, *, little=True, channels=1, scale=1.0):
    """Write a PFM by hand, byte by byte (independent of the reader)."""
    a = np.asarray(rows_top_to_bottom, dtype=float)
    h, w = a.shape[:2]
    header = (b"Pf" if channels == 1 else b"PF") + f"\n{w} {h}\n".encode()
    header += f"{-scale if little else scale}\n".encode()
    fmt = "<f" if little else ">f"
    body = b""
    for r in range(h - 1, -1, -1):  # bottom row first
        for c in range(w):
            vals = [a[r, c]] if channels == 1 else list(a[r, c])
            for v in vals:
                body += struct.pack(fmt, v)
    path.write_bytes(header + body)
    return path


def fill_reference(cue, invalid, farther=min):
    """Slow, loop-based statement of the filling rule."""
    h, w = cue.shape
    out = cue.astype(float).copy()
    row_has = [not invalid[r].all() for r in range(h)]
    for r in range(h):
        if not row_has[r]:
            continue
        for c in range(w):
            if not invalid[r, c]:
                continue
            lv = next((cue[r, k] for k in range(c - 1, -1, -1) if not invalid[r, k]), None)
            rv = next((cue[r, k] for k in range(c + 1, w) if not invalid[r, k]), None)
            cands = [v for v in (lv, rv) if v is not None]
            out[r, c] = farther(cands)
    for r in range(h):
        if not row_has[r]:
            best = min((abs(r - k), k) for k in range(h) if row_has[k])[1]
            out[r] = out[best]
    return out


# --------------------------------------------------------------------------- intensity


def test_png_8bit_round_trip(tmp_path):
    a = np.array([[0, 51, 255], [128, 1, 254]], dtype=np.uint8)
    iio.imwrite(tmp_path / "i.png", a)
    got = load_intensity(tmp_path / "i.png")
    assert got.dtype == np.float64 and got.shape == (2, 3)
    np.testing.assert_allclose(got, a / 255.0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("ext", [".png", ".tif"])
def test_16bit_round_trip(tmp_path, ext):
    a = np.array([[0, 1, 65535], [30000, 65534, 12345]], dtype=np.uint16)
    iio.imwrite(tmp_path / f"i{ext}", a)
    np.testing.assert_allclose(load_intensity(tmp_path / f"i{ext}"), a / 65535.0, atol=1e-15)


def test_float_npy_and_tiff(tmp_path):
    a = np.array([[0.0, 0.25], [0.5, 1.0]])
    np.save(tmp_path / "i.npy", a)
    np.testing.assert_array_equal(load_intensity(tmp_path / "i.npy"), a)
    iio.imwrite(tmp_path / "f.tif", a.astype(np.float32))
    np.testing.assert_allclose(load_intensity(tmp_path / "f.tif"), a, atol=1e-7)


def test_colour_to_rec709_luminance_and_alpha_dropped(tmp_path):
    rgba = np.zeros((1, 4, 4), dtype=np.uint8)
    rgba[0, 0] = [255, 0, 0, 0]  # red, transparent: alpha must be ignored
    rgba[0, 1] = [0, 255, 0, 255]
    rgba[0, 2] = [0, 0, 255, 17]
    rgba[0, 3] = [100, 100, 100, 200]  # grey keeps its value
    iio.imwrite(tmp_path / "c.png", rgba)
    got = load_intensity(tmp_path / "c.png")
    np.testing.assert_allclose(got[0], [0.2126, 0.7152, 0.0722, 100 / 255], atol=1e-12)


def test_grey_alpha_png(tmp_path):
    la = np.zeros((2, 2, 2), dtype=np.uint8)
    la[..., 0] = [[10, 20], [30, 40]]
    la[..., 1] = 7
    iio.imwrite(tmp_path / "la.png", la)
    np.testing.assert_allclose(load_intensity(tmp_path / "la.png"), la[..., 0] / 255)


@pytest.mark.parametrize(
    "name, setup, message",
    [
        ("missing.png", None, "does not exist"),
        ("x.jpg", b"abc", "unknown extension '.jpg'"),
        ("noext", b"abc", "unknown extension '(none)'"),
        ("bad.png", b"this is not a png", "cannot be read as .png"),
        ("bad.npy", b"not numpy", "cannot be read as .npy"),
    ],
)
def test_intensity_file_errors(tmp_path, name, setup, message):
    p = tmp_path / name
    if setup is not None:
        p.write_bytes(setup)
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_intensity(p)


def test_directory_is_not_a_file(tmp_path):
    (tmp_path / "d.png").mkdir()
    with pytest.raises(InputError, match="is not a file"):
        load_intensity(tmp_path / "d.png")


@pytest.mark.parametrize(
    "array, message",
    [
        (np.zeros((0, 4)), "no pixels"),
        (
            np.array([[0.1, np.nan], [0.2, 0.3]]),
            r"1 NaN or infinite values, the first at \(row 0, col 1\)",
        ),
        (np.array([[0.1, 0.2], [np.inf, 0.3]]), r"first at \(row 1, col 0\)"),
        (np.array([[0.1, -0.2]]), "negative values"),
        (np.array([[0.5, 1.5, 2.0]]), r"2 values above 1 .*scale a float image to \[0, 1\]"),
        (np.array([[1, 2]], dtype=np.int32), "int32 integer data"),
        (np.zeros((2, 3, 5)), r"array shape \(2, 3, 5\)"),
        (np.zeros((2, 3, 4, 2)), "give one 2-D image"),
        (np.array([["a", "b"]]), "give numbers"),
    ],
)
def test_intensity_bad_values(tmp_path, array, message):
    np.save(tmp_path / "a.npy", array)
    with pytest.raises(InputError, match=message):
        load_intensity(tmp_path / "a.npy")


def test_error_messages_are_one_line(tmp_path):
    np.save(tmp_path / "a.npy", np.array([[np.nan]]))
    (tmp_path / "b.png").write_bytes(b"junk")
    for p in (tmp_path / "a.npy", tmp_path / "b.png", tmp_path / "none.tif"):
        with pytest.raises(InputError) as e:
            load_intensity(p)
        assert "\n" not in str(e.value)


def test_bool_npy_is_zero_one(tmp_path):
    np.save(tmp_path / "b.npy", np.array([[True, False]]))
    np.testing.assert_array_equal(load_intensity(tmp_path / "b.npy"), [[1.0, 0.0]])


# --------------------------------------------------------------------------- PFM


@pytest.mark.parametrize("little", [True, False])
def test_pfm_reader_orientation_and_endianness(tmp_path, little):
    rows = [[1.0, 2.0, 3.0], [4.0, 5.5, -6.25]]  # row 0 is the top
    p = write_pfm(tmp_path / "d.pfm", rows, little=little, scale=3.0)
    got = read_pfm(p)
    assert got.shape == (2, 3)
    np.testing.assert_array_equal(got, rows)


def test_pfm_colour(tmp_path):
    rows = np.arange(2 * 2 * 3, dtype=float).reshape(2, 2, 3)
    p = write_pfm(tmp_path / "c.pfm", rows, channels=3)
    np.testing.assert_array_equal(read_pfm(p), rows)


def test_pfm_inf_is_kept_by_reader_and_filled_by_load_cue(tmp_path):
    rows = [[5.0, np.inf, np.inf, 2.0, np.inf, 7.0, np.inf]]
    p = write_pfm(tmp_path / "d.pfm", rows)
    assert np.isposinf(read_pfm(p)).sum() == 4
    np.testing.assert_array_equal(load_cue(p), [[5, 2, 2, 2, 2, 7, 7]])
    # for a depth cue, farther is the larger value
    np.testing.assert_array_equal(load_cue(p, cue_kind="depth"), [[5, 5, 5, 2, 7, 7, 7]])


@pytest.mark.parametrize(
    "data, message",
    [
        (b"P6\n2 2\n255\n" + bytes(12), "no valid header"),
        (b"Pf\n2 2\n0.0\n" + bytes(16), "cannot be 0"),
        (b"Pf\n2 2\n-1.0\n" + bytes(10), "truncated"),
        (b"Pf\n0 2\n-1.0\n", "no pixels"),
    ],
)
def test_pfm_errors(tmp_path, data, message):
    (tmp_path / "x.pfm").write_bytes(data)
    with pytest.raises(InputError, match=message):
        load_cue(tmp_path / "x.pfm")


@pytest.mark.parametrize("bad", [np.nan, -np.inf])
def test_pfm_nan_and_minus_inf_are_errors(tmp_path, bad):
    p = write_pfm(tmp_path / "d.pfm", [[1.0, 2.0], [bad, 3.0]])
    with pytest.raises(InputError, match=r"first bad one at \(row 1, col 0\).*only \+inf marks"):
        load_cue(p)


# --------------------------------------------------------------------------- cue


def test_cue_keeps_units_of_16bit_png(tmp_path):
    a = np.array([[0, 1000], [40000, 7]], dtype=np.uint16)
    iio.imwrite(tmp_path / "d.png", a)
    np.testing.assert_array_equal(load_cue(tmp_path / "d.png"), a.astype(float))


def test_cue_inf_outside_pfm_is_error(tmp_path):
    np.save(tmp_path / "d.npy", np.array([[1.0, np.inf]]))
    with pytest.raises(
        InputError, match=r"0 NaN and 1 infinite.*non-finite values are not allowed in a .npy"
    ):
        load_cue(tmp_path / "d.npy")


def test_cue_invalid_zero(tmp_path):
    a = np.array([[3, 0, 0, 9], [0, 0, 0, 0], [4, 0, 8, 0]], dtype=np.uint8)
    iio.imwrite(tmp_path / "d.png", a)
    np.testing.assert_array_equal(load_cue(tmp_path / "d.png"), a)  # zeros kept by default
    got = load_cue(tmp_path / "d.png", invalid_zero=True)
    np.testing.assert_array_equal(got, [[3, 3, 3, 9], [3, 3, 3, 9], [4, 4, 8, 8]])


def test_cue_all_invalid(tmp_path):
    p = write_pfm(tmp_path / "d.pfm", [[np.inf, np.inf]])
    with pytest.raises(InputError, match="no valid pixel"):
        load_cue(p)
    np.save(tmp_path / "z.npy", np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"all are \+inf or 0"):
        load_cue(tmp_path / "z.npy", invalid_zero=True)


def test_cue_colour(tmp_path):
    grey = np.array([[10, 20], [30, 40]], dtype=np.uint8)
    iio.imwrite(tmp_path / "g.png", np.stack([grey] * 3, axis=-1))
    np.testing.assert_array_equal(load_cue(tmp_path / "g.png"), grey)
    rgb = np.stack([grey, grey, grey + 1], axis=-1)
    iio.imwrite(tmp_path / "c.png", rgb)
    with pytest.raises(InputError, match="channels differ"):
        load_cue(tmp_path / "c.png")


def test_cue_errors(tmp_path):
    with pytest.raises(InputError, match="unknown extension '.exr'"):
        load_cue(tmp_path / "d.exr")
    with pytest.raises(InputError, match="cue kind 'height' is unknown"):
        load_cue(tmp_path / "d.png", cue_kind="height")
    np.save(tmp_path / "e.npy", np.zeros((3, 0)))
    with pytest.raises(InputError, match="no pixels"):
        load_cue(tmp_path / "e.npy")


# --------------------------------------------------------------------------- filling


def test_fill_row_without_valid_pixels_takes_nearest_row():
    inf = np.inf
    cue = np.array(
        [
            [inf, inf, inf],
            [1.0, inf, 3.0],
            [inf, inf, inf],
            [inf, inf, inf],
            [inf, 5.0, inf],
            [inf, inf, inf],
        ]
    )
    got = fill_invalid(cue)
    expected = np.array([[1, 1, 3], [1, 1, 3], [1, 1, 3], [5, 5, 5], [5, 5, 5], [5, 5, 5]], float)
    # row 2 is 1 away from row 1 and 2 from row 4; row 3 is 1 away from row 4
    np.testing.assert_array_equal(got, expected)
    # a tie goes to the upper row
    tie = np.array([[1.0], [inf], [2.0]])
    np.testing.assert_array_equal(fill_invalid(tie), [[1.0], [1.0], [2.0]])


def test_fill_leaves_valid_pixels_and_input_untouched():
    cue = np.array([[1.0, np.inf, 4.0]])
    before = cue.copy()
    got = fill_invalid(cue)
    np.testing.assert_array_equal(cue, before)
    assert got[0, 0] == 1.0 and got[0, 2] == 4.0 and got[0, 1] == 1.0


def test_fill_errors():
    with pytest.raises(InputError, match="no valid pixel"):
        fill_invalid(np.full((2, 2), np.inf))
    with pytest.raises(InputError, match="mask has shape"):
        fill_invalid(np.ones((2, 2)), np.zeros((2, 3), bool))
    with pytest.raises(InputError, match="2-D image"):
        fill_invalid(np.ones(4))
    with pytest.raises(InputError, match="outside the invalid pixels"):
        fill_invalid(np.array([[np.nan, 1.0]]), np.array([[False, False]]))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 7),
    st.integers(1, 9),
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 0.95),
    st.sampled_from(["disparity", "depth"]),
)
def test_fill_matches_loop_reference(h, w, seed, p_invalid, kind):
    rng = np.random.default_rng(seed)
    cue = rng.integers(1, 50, size=(h, w)).astype(float)
    invalid = rng.random((h, w)) < p_invalid
    if invalid.all():
        invalid[rng.integers(h), rng.integers(w)] = False
    cue_in = np.where(invalid, np.inf, cue)
    got = fill_invalid(cue_in, cue_kind=kind)
    ref = fill_reference(cue, invalid, farther=max if kind == "depth" else min)
    np.testing.assert_array_equal(got, ref)
    assert np.isfinite(got).all()


@settings(max_examples=30, deadline=None)
@given(
    h=st.integers(1, 6), w=st.integers(1, 6), little=st.booleans(), seed=st.integers(0, 2**32 - 1)
)
def test_pfm_round_trip_random(h, w, little, seed, tmp_path_factory):
    rows = np.random.default_rng(seed).normal(0, 100, size=(h, w)).astype(np.float32)
    p = write_pfm(tmp_path_factory.mktemp("pfm") / "r.pfm", rows, little=little)
    np.testing.assert_array_equal(read_pfm(p), rows)
    np.testing.assert_array_equal(load_cue(p), rows.astype(np.float64))
