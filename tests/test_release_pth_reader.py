"""The torch-free checkpoint reader against files written by torch.save (../shared/parity/pth_format)."""

from __future__ import annotations

import os
import pickle
import posix
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mamv2xcalib_jax.release.pth_reader import (
    CheckpointFormatError,
    UnsafeCheckpointError,
    load_pickled,
    read_checkpoint,
)

PTH_FORMAT = Path(__file__).resolve().parents[1].parent / "shared" / "parity" / "pth_format"


@pytest.fixture(scope="module")
def pth_format() -> Path:
    """The folder of torch-written files; the tests that read them skip where it is absent."""
    if not (PTH_FORMAT / "expected.npz").exists():
        pytest.skip(f"the torch-written test files are not at {PTH_FORMAT}")
    return PTH_FORMAT


@pytest.fixture(scope="module")
def expected(pth_format):
    with np.load(pth_format / "expected.npz") as data:
        return {key: data[key] for key in data}


@pytest.mark.parametrize("name, legacy", [
    ("release_style_checkpoint.tar", False), ("bare_state_dict.pth", False), ("legacy_format.pth", True)])
def test_every_tensor_matches_torch_bit_for_bit(expected, name, legacy):
    checkpoint = read_checkpoint(PTH_FORMAT / name)
    assert checkpoint.legacy_format is legacy
    assert list(checkpoint.state_dict) == list(expected)  # the file's order
    for key, truth in expected.items():
        array = checkpoint.state_dict[key]
        assert array.dtype == truth.dtype and array.shape == truth.shape, key
        np.testing.assert_array_equal(array, truth, err_msg=key)
        assert array.flags.c_contiguous, key


def test_views_of_one_storage_are_independent_copies(expected):
    state = read_checkpoint(PTH_FORMAT / "bare_state_dict.pth").state_dict
    # view_of_base is base[1:3, 2:5] of one shared storage (offset 8, strides (6, 1)): its values
    # are base's, yet writing to one returned array leaves the other alone.
    np.testing.assert_array_equal(state["view_of_base"], state["base"][1:3, 2:5])
    state["base"][...] = -1.0
    np.testing.assert_array_equal(state["view_of_base"], expected["view_of_base"])


def test_training_checkpoint_keeps_its_other_entries(pth_format):
    checkpoint = read_checkpoint(pth_format / "release_style_checkpoint.tar")
    extras = checkpoint.extras
    assert sorted(extras) == ["config", "epoch", "optimizer", "train_loss", "val_loss"]
    assert isinstance(extras["config"], dict) and isinstance(extras["epoch"], int)
    optimizer = extras["optimizer"]
    assert set(optimizer) == {"state", "param_groups"}
    shapes = [state["exp_avg"].shape for state in optimizer["state"].values()]
    # Adam's moments have the shapes of the parameters they belong to.
    assert shapes == [checkpoint.state_dict[k].shape for k in ("conv.weight", "conv.bias", "fc.weight", "fc.bias")]


def test_code_execution_file_is_refused_and_nothing_runs(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "system", lambda *args: calls.append(args))
    monkeypatch.setattr(posix, "system", lambda *args: calls.append(args))
    if not (PTH_FORMAT / "code_execution.pth").exists():
        pytest.skip(f"no {PTH_FORMAT / 'code_execution.pth'}")
    with pytest.raises(UnsafeCheckpointError, match=r"posix\.system"):
        load_pickled(PTH_FORMAT / "code_execution.pth")
    with pytest.raises(UnsafeCheckpointError, match=r"posix\.system"):
        read_checkpoint(PTH_FORMAT / "code_execution.pth")
    assert calls == []


class _CreatesAFile:
    """Unpickles by calling open(path, "w"): a live payload with a visible side effect."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


def _zip_checkpoint(path: Path, pickled: bytes, storages: dict[str, bytes] | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("archive/data.pkl", pickled)
        archive.writestr("archive/byteorder", "little")
        for key, raw in (storages or {}).items():
            archive.writestr(f"archive/data/{key}", raw)
    return path


def test_a_live_payload_is_refused_before_it_runs(tmp_path):
    target = tmp_path / "created_by_the_payload"
    payload = pickle.dumps({"config": _CreatesAFile(target)}, protocol=2)
    pickle.loads(payload)["config"].close()  # plain pickle runs it ...
    assert target.exists()
    target.unlink()
    with pytest.raises(UnsafeCheckpointError, match=r"io\.open|builtins\.open"):
        load_pickled(_zip_checkpoint(tmp_path / "evil.pth", payload))
    assert not target.exists()  # ... the reader does not


def test_a_tensor_reaching_past_its_storage_is_refused(tmp_path, pth_format):
    with zipfile.ZipFile(pth_format / "bare_state_dict.pth") as archive:
        pickled = archive.read("bare_state_dict/data.pkl")
        storages = {name.rsplit("/", 1)[1]: archive.read(name) for name in archive.namelist() if "/data/" in name}
    # conv.weight [4,3,3,3] has strides (27, 9, 3, 1) over 108 floats; stride 99 would read past them.
    strides = b"K\x1bK\tK\x03K\x01"
    assert pickled.count(strides) == 1
    broken = _zip_checkpoint(tmp_path / "broken.pth", pickled.replace(strides, b"K\x63K\tK\x03K\x01"), storages)
    with pytest.raises(CheckpointFormatError, match="reads element"):
        read_checkpoint(broken)


def test_files_that_are_not_checkpoints(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_checkpoint(tmp_path / "missing.pth")
    (tmp_path / "text.pth").write_text("not a checkpoint")
    with pytest.raises(CheckpointFormatError, match="neither a torch zip checkpoint nor a legacy one"):
        read_checkpoint(tmp_path / "text.pth")
    listing = _zip_checkpoint(tmp_path / "list.pth", pickle.dumps([1, 2], protocol=2))
    with pytest.raises(CheckpointFormatError, match="neither a state dict"):
        read_checkpoint(listing)
