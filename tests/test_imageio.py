"""The CS184 PNG encoding and its exact inverse, the watermark, and PNG/EXR reading."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from renderer import imageio
from renderer.errors import UserError


def test_every_code_interval_contains_the_radiance_that_produced_it():
    rng = np.random.default_rng(0)
    radiance = np.concatenate([
        rng.uniform(0, 0.8, 20000), 10.0 ** rng.uniform(-8, 1, 20000),
        imageio.THRESHOLDS[1:-1], np.nextafter(imageio.THRESHOLDS[1:-1], 0), [0.0, 5.0],
    ]).reshape(-1, 1, 1).repeat(3, axis=-1)
    codes = imageio.encode_cs184(radiance)
    lo, hi, clipped = imageio.decode_cs184(codes)
    assert np.all(lo <= radiance) and np.all(radiance < hi)
    assert np.array_equal(clipped, codes == 255)


def test_intervals_are_exact_and_ordered():
    t = imageio.THRESHOLDS
    assert t[0] == 0.0 and t[-1] == np.inf and np.all(np.diff(t) > 0)
    codes = np.arange(1, 256)
    assert np.array_equal(imageio.encode_cs184(t[1:-1]), codes)               # lower ends
    assert np.array_equal(imageio.encode_cs184(np.nextafter(t[1:-1], 0)), codes - 1)


def test_encoding_matches_the_formula_away_from_code_boundaries():
    rng = np.random.default_rng(1)
    radiance = rng.uniform(0, 1, (64, 64, 3))
    v = np.clip((radiance * np.sqrt(2)) ** (1 / 2.2), 0, 1) * 255
    near_boundary = np.abs(v - np.rint(v)) < 1e-4
    codes = imageio.encode_cs184(radiance)
    assert np.array_equal(codes[~near_boundary], np.floor(v[~near_boundary]))


def test_out_of_range_values_encode_as_the_binary_does():
    codes = imageio.encode_cs184(np.array([np.nan, -1.0, -0.0, np.inf, 1.0, 0.0]))
    assert codes.tolist() == [0, 0, 0, 255, 255, 0]


def test_clipped_codes_are_lower_bounds():
    lo, hi, clipped = imageio.decode_cs184(np.array([255, 254], dtype=np.uint8))
    assert clipped.tolist() == [True, False]
    assert hi[0] == np.inf and lo[0] == hi[1]
    assert lo[0] < 1 / np.sqrt(2) < 1.0001 * lo[0]      # v = 1 ⇔ L·√2 ≥ 1 (float rounding)


def test_watermark_mask_is_the_bottom_left_cs184():
    mask = imageio.watermark_mask(40, 60)
    assert mask.sum() == imageio.WATERMARK.sum() == 105
    assert np.array_equal(mask[35:, :48], imageio.WATERMARK)
    assert not mask[:35].any() and not mask[:, 48:].any()
    # The pattern's first column: "C" has pixels on the middle three rows only.
    assert mask[35:, 0].tolist() == [False, True, True, True, False]
    small = imageio.watermark_mask(3, 20)                 # binary crops to y < h, x < w
    assert np.array_equal(small, imageio.WATERMARK[2:, :20])


def test_burned_watermark_writes_255_and_masks_nothing_else(tmp_path):
    radiance = np.full((16, 64, 3), 0.1)
    imageio.write_png(tmp_path / "w.png", radiance)
    codes = imageio.read_png(tmp_path / "w.png")
    mask = imageio.watermark_mask(16, 64)
    assert np.all(codes[mask] == 255)
    assert np.all(codes[~mask] == imageio.encode_cs184(np.array([0.1]))[0])
    imageio.write_png(tmp_path / "plain.png", radiance, watermark=False)
    assert np.array_equal(imageio.read_png(tmp_path / "plain.png"),
                          imageio.encode_cs184(radiance))


def test_rate_image_colours():
    rgb = imageio.rate_colors(np.array([[0, 32, 64, 48]]), 64)
    assert rgb[0].tolist() == [[0, 0, 255], [0, 255, 0], [255, 0, 0], [127, 127, 0]]


def test_rate_png_round_trip(tmp_path):
    counts = np.arange(12).reshape(3, 4)
    imageio.write_rate_png(tmp_path / "x_rate.png", counts, 11)
    assert np.array_equal(imageio.read_png(tmp_path / "x_rate.png"),
                          imageio.rate_colors(counts, 11))


def _codes(h=5, w=7):
    return np.random.default_rng(2).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_reads_rgb_and_rgba(tmp_path):
    rgb = _codes()
    Image.fromarray(rgb, "RGB").save(tmp_path / "rgb.png")
    rgba = np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=-1)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "rgba.png")
    assert np.array_equal(imageio.read_png(tmp_path / "rgb.png"), rgb)
    assert np.array_equal(imageio.read_png(tmp_path / "rgba.png"), rgb)


def test_reads_grey_and_grey_alpha(tmp_path):
    grey = _codes()[..., 0]
    Image.fromarray(grey, "L").save(tmp_path / "l.png")
    Image.fromarray(np.stack([grey, np.full_like(grey, 255)], -1), "LA").save(tmp_path / "la.png")
    for name in ("l.png", "la.png"):
        assert np.array_equal(imageio.read_png(tmp_path / name), np.repeat(grey[..., None], 3, -1))


@pytest.mark.parametrize("bits", [8, 2])
def test_reads_palette(tmp_path, bits):
    """lodepng writes the rate image as a 2-bit palette PNG."""
    rng = np.random.default_rng(3)
    colours = rng.integers(0, 256, (2**bits, 3), dtype=np.uint8)
    index = rng.permutation(np.arange(20 * 20) % 2**bits).astype(np.uint8).reshape(20, 20)
    im = Image.fromarray(index, "P")
    im.putpalette(colours.ravel().tolist())
    im.save(tmp_path / "p.png", bits=bits)
    assert (tmp_path / "p.png").read_bytes()[24] == bits       # IHDR bit depth
    assert np.array_equal(imageio.read_png(tmp_path / "p.png"), colours[index])


def _raw_png(path, samples, colour_type):
    """A minimal 16-bit PNG (Pillow cannot write 16-bit RGB)."""
    h, w = samples.shape[:2]
    rows = b"".join(b"\0" + samples[y].astype(">u2").tobytes() for y in range(h))

    def chunk(kind, data):
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    header = struct.pack(">IIBBBBB", w, h, 16, colour_type, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                     + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def test_reads_16_bit(tmp_path):
    rgb = _codes()
    _raw_png(tmp_path / "rgb16.png", rgb.astype(np.uint16) * 257, 2)
    assert np.array_equal(imageio.read_png(tmp_path / "rgb16.png"), rgb)
    grey = rgb[..., 0]
    Image.fromarray(grey.astype(np.uint16) * 257).save(tmp_path / "g16.png")
    assert np.array_equal(imageio.read_png(tmp_path / "g16.png"), np.repeat(grey[..., None], 3, -1))


def test_truncated_png_is_a_user_error(tmp_path):
    Image.fromarray(_codes(64, 64), "RGB").save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError, match="cut.png"):
        imageio.read_png(tmp_path / "cut.png")


@pytest.mark.parametrize("content", [b"", b"not an image at all", b"\x89PNG\r\n\x1a\n"])
def test_not_an_image_is_a_user_error(tmp_path, content):
    (tmp_path / "bad.png").write_bytes(content)
    with pytest.raises(UserError, match="bad.png"):
        imageio.read_png(tmp_path / "bad.png")


def test_other_formats_and_missing_files_are_user_errors(tmp_path):
    Image.fromarray(_codes(), "RGB").save(tmp_path / "photo.png", format="JPEG")
    with pytest.raises(UserError, match="JPEG"):
        imageio.read_png(tmp_path / "photo.png")
    with pytest.raises(UserError, match="no such file"):
        imageio.read_png(tmp_path / "absent.png")


def test_exr_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    radiance = (rng.exponential(1.0, (6, 5, 3)) * 100).astype(np.float32)
    imageio.write_exr(tmp_path / "a.exr", radiance)
    assert np.array_equal(imageio.read_exr(tmp_path / "a.exr"), radiance)
    normals = rng.normal(size=(6, 5, 3)).astype(np.float32)
    imageio.write_exr(tmp_path / "b.exr", {"RGB": radiance, "normals": normals,
                                           "depth": radiance[..., 0]})
    layers = imageio.read_exr_layers(tmp_path / "b.exr")
    assert np.array_equal(layers["normals"], normals)
    assert np.array_equal(layers["depth"], radiance[..., 0])
    assert np.array_equal(imageio.read_exr(tmp_path / "b.exr"), radiance)
    imageio.write_exr(tmp_path / "y.exr", {"Y": radiance[..., 1]})
    assert np.array_equal(imageio.read_exr(tmp_path / "y.exr"),
                          np.repeat(radiance[..., 1:2], 3, -1))


def test_non_finite_exr_is_a_user_error_naming_the_pixel(tmp_path):
    radiance = np.ones((4, 6, 3), np.float32)
    radiance[2, 5, 1] = np.nan
    imageio.write_exr(tmp_path / "nan.exr", radiance)
    with pytest.raises(UserError, match=r"nan\.exr.*x=5, y=2"):
        imageio.read_exr(tmp_path / "nan.exr")


def test_bad_exr_is_a_user_error(tmp_path):
    (tmp_path / "junk.exr").write_bytes(b"junk")
    with pytest.raises(UserError, match="junk.exr"):
        imageio.read_exr(tmp_path / "junk.exr")
    with pytest.raises(UserError, match="no such file"):
        imageio.read_exr(tmp_path / "absent.exr")
