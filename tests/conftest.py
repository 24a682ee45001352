"""Process-wide numeric variations for the parity tests' host-independence check.

`.ci/run` passes as it is and also with any of these set (see README, "Numerics across hosts"):
    UGP_ORT_GRAPH_OPTIMIZATION   disable | basic | extended | all (read by OnnxEncoder)
    UGP_ORT_THREADS              onnxruntime intra-op threads where a caller sets none
    UGP_TORCH_THREADS            torch intra-op threads of the test process (applied here)
Each changes float reassociation the way another CPU's kernels do.
"""

from __future__ import annotations

import os


def pytest_configure(config) -> None:
    threads = os.environ.get("UGP_TORCH_THREADS")
    if threads:
        import torch

        torch.set_num_threads(int(threads))
