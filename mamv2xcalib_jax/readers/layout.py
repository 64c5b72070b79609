"""load_frames: detect a dataset folder's layout and read it with the matching reader."""

from __future__ import annotations

import pathlib

from mamv2xcalib_jax.readers.frame_folder import read_frame_folder
from mamv2xcalib_jax.readers.records import FrameRecord, data_error
from mamv2xcalib_jax.readers.tumtraf import is_tumtraf, read_tumtraf
from mamv2xcalib_jax.readers.v2x_seq import read_v2x_seq


def detect_layout(root: str | pathlib.Path) -> str:
    """'v2x_seq' if ROOT/cooperative/data_info.json exists, 'tumtraf' for the TUMTraf-V2X OpenLABEL
    folders, else 'frame_folder'. DataError if ROOT is not a folder."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise data_error("dataset folder not found", root)
    if (root / "cooperative" / "data_info.json").is_file():
        return "v2x_seq"
    if is_tumtraf(root):
        return "tumtraf"
    return "frame_folder"


def load_frames(root: str | pathlib.Path, split: str | None = None) -> list[FrameRecord]:
    """Reads a dataset folder of any supported layout.

    Args:
      root: the dataset folder.
      split: "train", "val", "test", or None for all frames.

    Returns:
      the split's FrameRecords (see read_v2x_seq, read_tumtraf, read_frame_folder for order and ids).
    """
    readers = {"v2x_seq": read_v2x_seq, "tumtraf": read_tumtraf, "frame_folder": read_frame_folder}
    return readers[detect_layout(root)](root, split)
