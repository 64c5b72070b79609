"""The sample pipeline: frame records -> prepared frames -> perturbed, batched network samples.

Re-exports only, resolved on first use, so that importing ``pipeline.config`` (for ``DataConfig``)
imports no image or point-cloud library.
"""

import importlib

_EXPORTS = {
    "DataConfig": "config", "data_preset": "config",
    "BatchLoader": "loader",
    "FrameSkipped": "samples", "PipelineStats": "samples", "PreparedFrame": "samples", "prepare_frame": "samples",
    "eval_angles": "perturbations", "rotation_and_target": "perturbations", "training_angles": "perturbations",
    "consecutive_sequences": "sequences",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
