"""Image reader: RGB order, header sizes, truncated / missing / corrupt files."""

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.readers import DataError, read_image, read_image_size
from tests.fixtures_data import OPENCALIB, requires_real_data, truncate, write_image


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_rgb_order_and_size(tmp_path, suffix):
    bgr = np.zeros((7, 11, 3), np.uint8)
    bgr[..., 0] = 255  # pure blue in OpenCV's BGR order
    path = tmp_path / f"blue{suffix}"
    cv2.imwrite(str(path), bgr)
    rgb = read_image(path)
    assert rgb.shape == (7, 11, 3) and rgb.dtype == np.uint8
    assert rgb[..., 2].min() > 240 and rgb[..., 0].max() < 15
    assert read_image_size(path) == (7, 11)


def test_grey_png_expanded(tmp_path):
    path = tmp_path / "g.png"
    cv2.imwrite(str(path), np.full((4, 5), 77, np.uint8))
    np.testing.assert_array_equal(read_image(path), np.full((4, 5, 3), 77, np.uint8))


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_truncated(tmp_path, suffix):
    path = write_image(tmp_path / f"t{suffix}", 64, 96)
    truncate(path, path.stat().st_size // 2)
    with pytest.raises(DataError, match=rf"truncated.*t\{suffix}.*frame 17"):
        read_image(path, frame="17")


def test_missing_and_corrupt(tmp_path):
    with pytest.raises(DataError, match=r"not found.*none\.jpg.*frame a"):
        read_image(tmp_path / "none.jpg", frame="a")
    with pytest.raises(DataError, match=r"not found.*none\.jpg"):
        read_image_size(tmp_path / "none.jpg")
    garbage = tmp_path / "garbage.jpg"
    garbage.write_bytes(b"this is not an image")
    with pytest.raises(DataError, match=r"cannot decode.*garbage\.jpg"):
        read_image(garbage)
    with pytest.raises(DataError, match=r"cannot decode.*garbage\.jpg"):
        read_image_size(garbage)
    header_only = truncate(write_image(tmp_path / "h.png", 8, 8), 20)
    with pytest.raises(DataError, match=r"PNG header.*h\.png"):
        read_image_size(header_only)


@requires_real_data
@pytest.mark.parametrize("relative", ["auto_calib_v2.0/data/ours/1/calib.jpg", "manual_calib/data/0.png"])
def test_real_images(relative):
    image = read_image(OPENCALIB / relative)
    assert image.shape == (1200, 1920, 3) and read_image_size(OPENCALIB / relative) == (1200, 1920)
    assert 20 < image.mean() < 235 and image.std() > 10
