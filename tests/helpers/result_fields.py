"""The fields of a registration result (Registration.to_dict, `ugp register --json`), written out
so that a field dropped or renamed in the code fails the tests that compare against it."""

RESULT_KEYS = {
    "transform",
    "ok",
    "confidence",
    "inliers",
    "num_correspondences",
    "estimator",
    "hypothesis",
    "attempts",
    "refined",
    "fitness",
    "translation_conditioning",
    "alignment_sharpness",
    "facing_sharpness",
    "corridor_shift",
    "timings_ms",
}
