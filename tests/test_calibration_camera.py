"""One camera's loaded data: the halves of the consistency check come from what is loaded."""

from mamv2xcalib_jax.calibration import camera
from mamv2xcalib_jax.calibration.camera import CameraData, Method, camera_halves
from mamv2xcalib_jax.refinement import RefineConfig


def test_halves_slice_the_loaded_frames_without_reading_them_again(monkeypatch):
    def no_read(record):
        raise AssertionError(f"frame {record} read again")

    monkeypatch.setattr(camera, "frame_from_record", no_read)
    records, frames = [f"record{i}" for i in range(5)], [f"frame{i}" for i in range(5)]
    data = CameraData("cam", records, [], frames, [("bad", "unreadable")])
    even, odd = camera_halves(data, None, Method(refine=RefineConfig()), None)
    assert (even.records, even.frames) == (records[0::2], frames[0::2])
    assert (odd.records, odd.frames) == (records[1::2], frames[1::2])
    assert even.skipped == odd.skipped == [] and even.batches == odd.batches == []
    assert even.name == odd.name == "cam"
