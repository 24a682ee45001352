"""Names of the rigid estimators (shared by the CLI, the service and the pipeline); no imports,
so `ugp --help` and argument parsing load nothing heavy."""

ESTIMATORS: tuple[str, ...] = ("lgr", "ransac", "sc2")
# Rigid estimators on the point correspondences (ugp_core.pipeline.coarse_to_fine). RANSAC is the
# default: it registers more pairs than LGR on the same correspondences. Chosen on the val split
# with an early compact checkpoint (10 m: 26 vs 14 of 31 pairs; 20 m: 8 vs 1 of 16); with the
# shipped one on the test worlds both register every 10 m pair, and mRR over 10-40 m is 76.5 vs
# 60.0 % (eval/estimator). Few all-inlier patches leave LGR's per-patch hypotheses all wrong.
DEFAULT_ESTIMATOR = "ransac"
