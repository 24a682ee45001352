"""UGP: LiDAR point-cloud registration (CVPR 2025 "Unlocking Generalization Power in LiDAR
Point Cloud Registration"), as a library, a CLI and an HTTP service.

Data flow: read (`ugp_core.io`) -> preprocess (`ugp_core.geometry`) -> encode (ONNX, exported from
`ugp_core.model`) -> match + estimate (`ugp_core.matching`) -> respond (`service`).
"""

__version__ = "0.1.0"
