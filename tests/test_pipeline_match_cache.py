"""The cached-encoding match path with the bundled model on the sample pair: patch pairs matched
in size groups give the correspondences of one (P, K, K) batch, and an encoding's lazily built
target_index is kept with that object only, reused across matches without changing an answer,
also by matches running at the same time (the service matches many sources against one cached
target)."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from ugp_core.assets import bundled_model_path, sample_pair
from ugp_core.io import read_points
from ugp_core.matching import extract_point_correspondences, log_optimal_transport
from ugp_core.pipeline import Encoding, Registrar
from ugp_core.pipeline.coarse_to_fine import match_encodings

MODEL_PATH = bundled_model_path()
pytestmark = pytest.mark.skipif(not MODEL_PATH.is_file(), reason="bundled model not installed")


@pytest.fixture(scope="module")
def registrar():
    return Registrar(MODEL_PATH, num_threads=1, fallback=None)


@pytest.fixture(scope="module")
def encodings(registrar):
    pair = sample_pair()
    return registrar.encode(read_points(pair.source)), registrar.encode(read_points(pair.target))


def _copy(encoding: Encoding) -> Encoding:
    return Encoding.from_bytes(encoding.to_bytes())


def test_size_groups_give_the_correspondences_of_one_batch(registrar, encodings):
    source, target = encodings
    matching, dustbin = registrar.config.matching, registrar._model.dustbin_score
    matches = match_encodings(source, target, matching, dustbin)
    src_points, src_features, src_masks = source.patches(matches.src_nodes)
    tgt_points, tgt_features, tgt_masks = target.patches(matches.tgt_nodes)
    scores = src_features @ tgt_features.transpose(0, 2, 1) / math.sqrt(src_features.shape[2])
    log_assignment = log_optimal_transport(
        scores,
        dustbin,
        matching.sinkhorn_iterations,
        src_masks,
        tgt_masks,
        tolerance=matching.sinkhorn_tolerance,
    )
    one_batch = extract_point_correspondences(
        src_points,
        tgt_points,
        src_masks,
        tgt_masks,
        np.exp(log_assignment[:, :-1, :-1]),
        k=matching.topk,
        threshold=matching.confidence_threshold,
        mutual=matching.mutual,
    )
    found = matches.correspondences
    assert len(found) == len(one_batch) > 1000
    np.testing.assert_array_equal(found.patch_index, one_batch.patch_index)
    np.testing.assert_array_equal(found.src_points, one_batch.src_points)
    np.testing.assert_array_equal(found.tgt_points, one_batch.tgt_points)
    # A group stops its Sinkhorn iterations at other moments than one batch does (converged
    # items ride along until enough have converged), so probabilities agree to the tolerance.
    np.testing.assert_allclose(found.scores, one_batch.scores, atol=matching.sinkhorn_tolerance)


def test_a_patch_cut_to_its_width_keeps_every_real_point(encodings):
    source, _ = encodings
    nodes = np.flatnonzero(source.node_masks)[:20]
    width = int(source.knn_masks[nodes].sum(axis=1).max())
    full, cut = source.patches(nodes), source.patches(nodes, width)
    assert width < source.knn_masks.shape[1]
    for whole, part in zip(full, cut, strict=True):
        np.testing.assert_array_equal(whole[:, :width], part)
    assert not full[2][:, width:].any()  # nothing but padding beyond the width


def test_the_target_index_is_built_once_per_encoding_and_not_shared(encodings):
    _, target = encodings
    copy = _copy(target)
    before = copy.nbytes
    index = copy.target_index
    assert copy.target_index is index  # kept with the object
    assert copy.nbytes == before  # what a cache accounted for stays true
    other = _copy(target)
    assert other.target_index is not index  # a restored copy builds its own
    np.testing.assert_array_equal(other.target_index.normals, index.normals)
    np.testing.assert_array_equal(index.tree.data, target.fine_points.astype(np.float64))


def test_matching_with_a_reused_index_gives_the_answer_of_fresh_encodings(registrar, encodings):
    source, target = encodings
    warm_source, warm_target = _copy(source), _copy(target)
    registrar.match(warm_target, warm_source)  # each encoding has been a target before
    registrar.match(warm_source, warm_target)
    warm = registrar.match(warm_source, warm_target)
    fresh = registrar.match(_copy(source), _copy(target))
    np.testing.assert_array_equal(warm.transform, fresh.transform)
    for name in ("inliers", "fitness", "translation_conditioning", "alignment_sharpness"):
        assert getattr(warm, name) == getattr(fresh, name)
    # The verification ran on the kept index (ICP's result is kept only where it raises the
    # fitness, which a near-exact global estimate may not leave room for).
    assert fresh.fitness > 0.5 and fresh.translation_conditioning > 0.0


def test_concurrent_matches_on_shared_encodings_give_the_serial_answer(registrar, encodings):
    """Four threads match the same two encodings (one KD-tree queried by all of them, its own
    query threads included) and each gets the answer of a match run alone."""
    source, target = _copy(encodings[0]), _copy(encodings[1])
    alone = registrar.match(source, target)
    with ThreadPoolExecutor(max_workers=4) as pool:
        answers = list(pool.map(lambda _: registrar.match(source, target), range(8)))
    for answer in answers:
        np.testing.assert_array_equal(answer.transform, alone.transform)
        assert (answer.confidence, answer.inliers, answer.fitness) == (
            alone.confidence,
            alone.inliers,
            alone.fitness,
        )
