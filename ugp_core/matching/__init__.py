"""Matching and estimation (numpy): superpoint matching, Sinkhorn with a dustbin, point
correspondence extraction, weighted Kabsch, local-to-global registration, RANSAC and SC^2.

This is the service's post-processing after the ONNX encoder; the torch training code uses the
same semantics.
"""

from ugp_core.matching.inliers import count_inliers, squared_residuals
from ugp_core.matching.kabsch import segment_weighted_kabsch, weighted_kabsch
from ugp_core.matching.lgr import LGRResult, local_to_global_registration
from ugp_core.matching.point_matching import Correspondences, extract_point_correspondences
from ugp_core.matching.ransac import ransac_registration
from ugp_core.matching.sinkhorn import log_optimal_transport
from ugp_core.matching.spatial_compatibility import sc2_registration
from ugp_core.matching.superpoints import superpoint_correspondences

__all__ = [
    "Correspondences",
    "LGRResult",
    "count_inliers",
    "extract_point_correspondences",
    "local_to_global_registration",
    "log_optimal_transport",
    "ransac_registration",
    "sc2_registration",
    "segment_weighted_kabsch",
    "squared_residuals",
    "superpoint_correspondences",
    "weighted_kabsch",
]
