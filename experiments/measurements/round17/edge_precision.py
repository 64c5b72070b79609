"""Depth edges of the real clouds thinned at random, against the edges of the whole cloud: how many of
the thinned cloud's depth edges lie at (or next to) a depth edge of the whole cloud (precision), and
how many of the whole cloud's edges among the kept points stay edges (recall); with each rule for a
gap: empty space (every missing neighbour, the rule of a regular scan), no evidence (none), and the
rule for a scan that is not regular (empty where the adjacent rows have no return there either).
Run: .venv/bin/python experiments/measurements/round17/edge_precision.py"""
import numpy as np

from mamv2xcalib_jax.readers import read_point_cloud
from mamv2xcalib_jax.refinement import lidar_features as lf

ROOT = "../shared/data/real/pjlab_opencalib/lidar2camera/"
for path in ("auto_calib_v2.0/data/ours/1/calib.pcd", "auto_calib_v2.0/data/ours/2/calib.pcd", "manual_calib/data/0.pcd"):
    points = read_point_cloud(ROOT + path)
    points = points[np.all(np.isfinite(points), 1) & (np.linalg.norm(points[:, :3], axis=1) > 0.5)]
    nb = lf.scan_neighbours(points)
    whole = lf.depth_edge_strength(nb).strength >= lf.DEPTH_EDGE_MIN
    near = whole.copy()
    for neighbour in (nb.left, nb.right, nb.up, nb.down):
        near |= np.where(neighbour >= 0, whole[np.maximum(neighbour, 0)], False)
    print(f"{path}: regular share {nb.regular_share:.2f}, depth edges {whole.mean():.3f} of the points")
    for keep in (0.5, 0.25):
        for seed in (0, 1):
            kept = np.flatnonzero(np.random.default_rng(seed).random(len(points)) < keep)
            thin = lf.scan_neighbours(points[kept])
            row = [f"  keep {keep} seed {seed}: regular share {thin.regular_share:.2f}"]
            as_regular = thin._replace(empty_left=thin.left < 0, empty_right=thin.right < 0,
                                       empty_down=thin.down < 0, empty_up=thin.up < 0)
            none = np.zeros(len(kept), bool)
            no_evidence = thin._replace(empty_left=none, empty_right=none, empty_down=none, empty_up=none)
            for rule, read in (("gap = empty space", as_regular), ("gap = no evidence", no_evidence),
                               ("empty where no adjacent row returned", thin)):
                edges = lf.depth_edge_strength(read).strength >= lf.DEPTH_EDGE_MIN
                row.append(f"{rule}: {edges.mean():.3f} edges, precision {near[kept][edges].mean():.2f}, "
                           f"recall {edges[whole[kept]].mean():.2f}")
            print("; ".join(row))
