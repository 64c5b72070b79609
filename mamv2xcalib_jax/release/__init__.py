"""Running the public PyTorch release's checkpoints: a torch-free reader, the key mapping, the loader."""

from mamv2xcalib_jax.release.loading import load_release_checkpoint, read_state_dict
from mamv2xcalib_jax.release.mapping import ReleaseMappingError
from mamv2xcalib_jax.release.pth_reader import CheckpointFormatError, UnsafeCheckpointError, read_checkpoint

__all__ = [
    "CheckpointFormatError",
    "ReleaseMappingError",
    "UnsafeCheckpointError",
    "load_release_checkpoint",
    "read_checkpoint",
    "read_state_dict",
]
