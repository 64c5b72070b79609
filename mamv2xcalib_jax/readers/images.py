"""Camera image I/O: RGB decoding with truncation checks, the stored size from the file header, undistortion."""

from __future__ import annotations

import pathlib
import struct

import cv2
import numpy as np

from mamv2xcalib_jax.readers.records import data_error

_JPEG_SOI, _JPEG_EOI, _JPEG_SOS = b"\xff\xd8", b"\xff\xd9", b"\xff\xda"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"
# Start-of-frame markers C0..CF carry the size, except DHT (C4), JPG (C8) and DAC (CC).
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _check_complete(data: bytes, path: pathlib.Path, frame: str | None) -> None:
    if data.startswith(_JPEG_SOI):
        # Entropy-coded data byte-stuffs 0xFF, so an EOI after the last start-of-scan ends the image.
        if data.rfind(_JPEG_EOI) < data.rfind(_JPEG_SOS):
            raise data_error("JPEG truncated: no end-of-image marker after the last scan", path, frame)
    elif data.startswith(_PNG_SIGNATURE):
        if _PNG_IEND not in data[-64:]:
            raise data_error("PNG truncated: no IEND chunk at the end", path, frame)


def read_image(path: str | pathlib.Path, frame: str | None = None) -> np.ndarray:
    """Reads an image file as RGB.

    Args:
      path: a JPEG, PNG or any other format OpenCV decodes.
      frame: the frame id, only used in error messages.

    Returns:
      uint8 [H, W, 3] RGB (grey images are expanded to three channels).

    Raises:
      DataError: naming the file (and frame) if it is missing, truncated or undecodable.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise data_error("image file not found", path, frame)
    data = path.read_bytes()
    _check_complete(data, path, frame)
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise data_error("cannot decode image (corrupt or unsupported format)", path, frame)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def undistort_image(image: np.ndarray, K: np.ndarray, distortion: np.ndarray | None) -> np.ndarray:
    """The image undistorted with OpenCV keeping K (so K then projects pinhole into it), or the image
    itself when there is no non-zero distortion coefficient.

    Args: image: [H, W, C]; K: [3, 3]; distortion: OpenCV coefficients [k] or None. Returns: [H, W, C].
    """
    if distortion is None or not np.any(np.asarray(distortion) != 0):
        return image
    return cv2.undistort(image, np.asarray(K, np.float64), np.asarray(distortion, np.float64))


def _jpeg_size(f, path: pathlib.Path, frame: str | None) -> tuple[int, int]:
    f.seek(2)
    while True:
        marker = f.read(2)
        if len(marker) < 2 or marker[0] != 0xFF:
            raise data_error("JPEG header has no start-of-frame marker (truncated or corrupt)", path, frame)
        kind = marker[1]
        if kind == 0xFF:  # fill byte before a marker
            f.seek(-1, 1)
            continue
        if kind in (0x01, *range(0xD0, 0xD8)):  # markers without a length field
            continue
        length_bytes = f.read(2)
        if len(length_bytes) < 2:
            raise data_error("JPEG header truncated", path, frame)
        (length,) = struct.unpack(">H", length_bytes)
        if kind in _JPEG_SOF:
            sof = f.read(5)
            if len(sof) < 5:
                raise data_error("JPEG header truncated", path, frame)
            _, height, width = struct.unpack(">BHH", sof)
            return height, width
        f.seek(length - 2, 1)


def read_image_size(path: str | pathlib.Path, frame: str | None = None) -> tuple[int, int]:
    """Returns (height, width) of a stored image, from the header for JPEG/PNG (no decoding).

    Args:
      path: the image file; formats other than JPEG and PNG are decoded in full.
      frame: the frame id, only used in error messages.

    Raises:
      DataError: naming the file (and frame) if it is missing or its header is unreadable.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise data_error("image file not found", path, frame)
    with open(path, "rb") as f:
        head = f.read(24)
        if head.startswith(_JPEG_SOI):
            return _jpeg_size(f, path, frame)
        if head.startswith(_PNG_SIGNATURE):
            if len(head) < 24 or head[12:16] != b"IHDR":
                raise data_error("PNG header truncated or corrupt", path, frame)
            width, height = struct.unpack(">II", head[16:24])
            return height, width
    return read_image(path, frame).shape[:2]
