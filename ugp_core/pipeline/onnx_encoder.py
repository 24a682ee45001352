"""The exported per-cloud encoder in an onnxruntime CPU session, fed from ugp_core.preprocess."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import onnxruntime as ort
from onnxruntime.capi import onnxruntime_pybind11_state as ort_errors

from ugp_core.cpus import available_cpus
from ugp_core.pipeline.model_metadata import ModelMetadata
from ugp_core.preprocess import CloudInputs, named_encoder_arrays

# onnxruntime graph optimisation levels by name. Every level computes the same function up to float
# reassociation; UGP_ORT_GRAPH_OPTIMIZATION picks one for a whole process (the parity tests run
# under each, as another CPU's kernels would reassociate differently).
GRAPH_OPTIMIZATION_LEVELS = {
    "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
    "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
    "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
    "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
}
GRAPH_OPTIMIZATION_ENV = "UGP_ORT_GRAPH_OPTIMIZATION"
THREADS_ENV = "UGP_ORT_THREADS"  # intra-op threads of sessions whose caller sets none
# Peak memory of one encoder run has three parts. The attention's M x M x 64 geometric embedding
# and scores grow with the square of the superpoints M. The KPConv influences of a pyramid stage s
# are (N_s x K_s + N_{s+1} x K_s) x 15 floats (its neighbour and subsampling sets, both at its
# radius) with their gathered neighbours and intermediates; stages run one after another, so the
# widest stage counts, not their sum. And the per-point features of the two finest stages, which
# the decoder keeps for its skip connections, count once per point of stages 0 and 1: with few
# neighbours a point (the 0.5 m input grid's 17 at stage 0) they are a large share. A dense volume
# (300k points spread over 50 x 50 x 8 m: 136k stage-0 points, 288 superpoints) is dominated by
# the last two.
# Measured: VmHWM increment of one run, bundled model, 1 thread, arena off, 24 clouds (lattices
# M=353-1431, uniform boxes of 20k-500k points with M=72-648, the sample pair, analytic 64- and
# 128-beam scans): `python -m bench.bench_encoder_memory` (figures in its docstring). These are the
# smallest round constants (grid search) whose estimate bounds every measured cloud within 3 %; it
# exceeds the measurement by up to 1.5x for dense boxes and 1.2x for scans.
ENCODER_BYTES_PER_SUPERPOINT_PAIR = 1200
ENCODER_BYTES_PER_NEIGHBOR_ENTRY = 120
ENCODER_BYTES_PER_FINE_POINT = 1000
ENCODER_BASE_BYTES = 30 * 2**20


# What onnxruntime raises for a file that is not a loadable model (they derive from Exception).
_LOAD_ERRORS = (
    ort_errors.Fail,
    ort_errors.InvalidArgument,
    ort_errors.InvalidGraph,
    ort_errors.InvalidProtobuf,
    ort_errors.NoSuchFile,
    ort_errors.NotImplemented,
)


def widest_stage_neighbors(inputs: CloudInputs) -> tuple[int, int]:
    """(stage s, neighbour entries N_s x K_s + N_{s+1} x K_s) of the pyramid stage with the
    most entries (the last stage has no subsampling set)."""
    pyramid = inputs.pyramid
    entries = [
        neighbors.size + (pyramid.subsampling[s].size if s < len(pyramid.subsampling) else 0)
        for s, neighbors in enumerate(pyramid.neighbors)
    ]
    widest = int(np.argmax(entries))
    return widest, int(entries[widest])


def fine_stage_points(inputs: CloudInputs) -> int:
    """Points of pyramid stages 0 and 1 (of stage 0 alone for a one-stage pyramid)."""
    return sum(points.shape[0] for points in inputs.pyramid.points[:2])


def encoder_memory_estimate(inputs: CloudInputs) -> int:
    """Bytes one encoder run is estimated to need for the preprocessed cloud `inputs`."""
    num_superpoints = inputs.superpoints.shape[0]
    _, entries = widest_stage_neighbors(inputs)
    return (
        ENCODER_BASE_BYTES
        + ENCODER_BYTES_PER_SUPERPOINT_PAIR * num_superpoints * num_superpoints
        + ENCODER_BYTES_PER_NEIGHBOR_ENTRY * entries
        + ENCODER_BYTES_PER_FINE_POINT * fine_stage_points(inputs)
    )


def graph_optimization_level(name: str | None = None) -> ort.GraphOptimizationLevel | None:
    """The level called `name` (None: $UGP_ORT_GRAPH_OPTIMIZATION, else None: the model's
    default, see OnnxEncoder)."""
    name = name or os.environ.get(GRAPH_OPTIMIZATION_ENV)
    if name is None:
        return None
    if name not in GRAPH_OPTIMIZATION_LEVELS:
        raise ValueError(
            f"graph optimisation {name!r} (from {GRAPH_OPTIMIZATION_ENV} or the caller) "
            f"is not one of {sorted(GRAPH_OPTIMIZATION_LEVELS)}"
        )
    return GRAPH_OPTIMIZATION_LEVELS[name]


def _session(
    path: str | os.PathLike,
    level: ort.GraphOptimizationLevel,
    num_threads: int | None,
    memory_arena: bool,
) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.graph_optimization_level = level
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.intra_op_num_threads = num_threads or 0
    # One graph runs at a time per call; parallelism comes from intra-op threads (and the
    # service's own worker pool), so inter-op threads would only oversubscribe the cores.
    options.inter_op_num_threads = 1
    # Idle intra-op threads would spin-wait between kernels: CPU taken from the numpy stages
    # and from concurrent requests on a 2-core host (measured on a shared 2-core machine:
    # 2 threads 784 ms spinning vs 515 ms not spinning for one 13k-point scan).
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    # Without the arena, tensors go back to malloc after each run, and the memory bound
    # (encoder_memory_estimate) was measured that way. A plain arena keeps the peak of the
    # largest request for the life of the process (7-16 GB after one hostile cloud; M=726
    # superpoints leaves RSS at 794 MB with it, 197 MB without): memory_arena turns it on
    # for processes that run one pair (see OnnxEncoder).
    options.enable_cpu_mem_arena = memory_arena
    # A memory pattern is planned per input shape and every cloud has new shapes, so it never
    # pays; with the arena its block comes on top of the arena's (RSS 448 MB after a sample
    # target run that started at 158 MB; 168 MB without the pattern, peak 512 -> 477 MB).
    options.enable_mem_pattern = not memory_arena
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except _LOAD_ERRORS as exc:
        raise ValueError(f"{path}: onnxruntime cannot load it as a model: {exc}") from None


class OnnxEncoder:
    """onnxruntime session of a UGP encoder export plus its parsed metadata. Thread-safe: one
    session serves concurrent `run` calls, and admits as many at a time as the CPUs hold sets of
    its intra-op threads; the others wait their turn."""

    def __init__(
        self,
        path: str | os.PathLike,
        num_threads: int | None = None,
        graph_optimization: str | None = None,
        memory_arena: bool = False,
    ):
        """path: .onnx file written by export/; num_threads: onnxruntime intra-op threads
        (None: $UGP_ORT_THREADS, else onnxruntime's default, one per physical core);
        graph_optimization: a key of GRAPH_OPTIMIZATION_LEVELS (None: $UGP_ORT_GRAPH_OPTIMIZATION,
        else "disable" for a graph export/cpu_graph.py saved optimised, whose passes are done,
        and "all" for any other); memory_arena: run on onnxruntime's CPU arena, kept for the
        life of the session, so a second cloud reuses the first one's regions (`ugp register`,
        training paused, 2-core VM, 3 runs each: register() 996-1050 ms shrinking the arena after
        each run, 802-1057 ms keeping it; peak RSS 511 -> 478 MB). It saves the page faults of
        fresh allocations (one process, 2 threads, loaded 2-core host, off -> on: encode CPU
        1.61 -> 0.95 s for the sample source, 2.12 -> 1.17 s for the target; peak RSS 534 -> 463
        and 641 -> 514 MB), but its power-of-two regions overshoot on dense volumes
        (bench/bench_encoder_memory.py, 1 thread: a 100k-point 84 x 84 x 8 m box peaks +1969 MiB
        against 1374 without, above encoder_memory_estimate's 1622; the sample scans +322 / +320
        against 392 / 476): for one-shot runs on LiDAR scans (`ugp register`), not for a process
        that bounds its memory by the estimate (the service)."""
        if num_threads is None and os.environ.get(THREADS_ENV):
            try:
                num_threads = int(os.environ[THREADS_ENV])
            except ValueError:
                raise ValueError(
                    f"{THREADS_ENV}={os.environ[THREADS_ENV]!r} is not an integer"
                ) from None
        if num_threads is not None and num_threads < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {num_threads}")
        level = graph_optimization_level(graph_optimization)
        # A saved optimised graph needs no passes (~1 s of session start saved); whether the file
        # is one shows in its metadata, read from this first session.
        first = ort.GraphOptimizationLevel.ORT_DISABLE_ALL if level is None else level
        self.session = _session(path, first, num_threads, memory_arena)
        self.metadata = ModelMetadata.from_props(
            dict(self.session.get_modelmeta().custom_metadata_map), str(path)
        )
        if level is None and not self.metadata.graph_optimized:
            self.session = _session(
                path, ort.GraphOptimizationLevel.ORT_ENABLE_ALL, num_threads, memory_arena
            )
        graph_inputs = tuple(node.name for node in self.session.get_inputs())
        if graph_inputs != self.metadata.input_names:
            raise ValueError(
                f"{path}: graph inputs {graph_inputs} differ from metadata "
                f"{self.metadata.input_names}"
            )
        self._output_names = list(self.metadata.output_names)
        # A run already spreads over its intra-op threads (by default one per core), so two runs
        # at once only trade time slices and each finishes late (measured: two encodes at once on
        # 2 cores with 2 threads each took 1.6-1.9 s summed against 2 x 344 ms one after the
        # other). Runs beyond CPUs // threads wait instead.
        threads = num_threads or available_cpus()
        self.max_concurrent_runs = max(1, available_cpus() // threads)
        self._turns = threading.BoundedSemaphore(self.max_concurrent_runs)

    def run(
        self, inputs: CloudInputs, timings: dict[str, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Preprocessed cloud -> (superpoint_features (M, d), fine_features (N1, df)) float32.
        timings: when given, the run's own wall time (not the wait for a turn) is added to
        timings["encode"] in ms."""
        named = named_encoder_arrays(inputs)
        feed = {name: named[name] for name in self.metadata.input_names}
        with self._turns:
            start = time.perf_counter()
            superpoint_features, fine_features = self.session.run(self._output_names, feed)
            if timings is not None:
                elapsed_ms = 1e3 * (time.perf_counter() - start)
                timings["encode"] = timings.get("encode", 0.0) + elapsed_ms
        return superpoint_features, fine_features
