"""calibrate with the alignment gate scoring at another scale (the gate's config and the score's scale
set here), the rest of the command line as given.

Run: .venv/bin/python experiments/measurements/round13/gate_scale.py SEARCH_DEG SCALE calibrate ARGS...
(SEARCH_DEG: the RefineConfig search half-width whose coarsest decay length is a sixth of it; SCALE:
the map index, 0 coarsest, -1 finest).
"""

import functools
import sys

from mamv2xcalib_jax import cli
from mamv2xcalib_jax.calibration import camera
from mamv2xcalib_jax.refinement import RefineConfig, alignment_score

search_deg, scale, *argv = sys.argv[1:]
camera.GATE_CONFIG = RefineConfig(search_deg=float(search_deg))
camera.alignment_score = functools.partial(alignment_score, scale=int(scale))
sys.exit(cli.main(argv))
