"""Names of the rigid estimators (shared by the CLI, the service and the pipeline); no imports,
so `ugp --help` and argument parsing load nothing heavy."""

ESTIMATORS: tuple[str, ...] = ("lgr", "ransac", "sc2")
# Rigid estimators on the point correspondences (ugp_core.pipeline.coarse_to_fine), each followed
# by ICP refinement. RANSAC is the default: with the shipped model on the hdl64 test worlds
# (eval/estimator) it reaches mRR 96.1 % over 10-40 m, as SC2 does, against 79.5 % for LGR, and
# costs a tenth of SC2's estimate time. Few all-inlier patches leave LGR's per-patch hypotheses
# all wrong.
DEFAULT_ESTIMATOR = "ransac"
