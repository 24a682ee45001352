"""MatchingConfig.parse_overrides: `ugp export --matching FIELD=VALUE` typed like each default."""

from __future__ import annotations

import pytest

from ugp_core.config import MatchingConfig


def test_values_are_typed_like_the_defaults():
    overrides = MatchingConfig.parse_overrides(
        [
            "num_superpoint_correspondences=512",
            "mutual=false",
            "acceptance_radius=0.5",
            "sinkhorn_tolerance=none",
        ]
    )
    assert overrides == {
        "num_superpoint_correspondences": 512,
        "mutual": False,
        "acceptance_radius": 0.5,
        "sinkhorn_tolerance": None,
    }
    assert type(overrides["num_superpoint_correspondences"]) is int
    config = MatchingConfig(**overrides)
    assert config.num_superpoint_correspondences == 512 and config.topk == MatchingConfig().topk


@pytest.mark.parametrize(
    ("item", "names"),
    [
        ("topk", "FIELD=VALUE"),
        ("no_such_field=1", "num_superpoint_correspondences"),
        ("topk=two", "int"),
        ("mutual=maybe", "bool"),
        ("acceptance_radius=none", "float"),
    ],
)
def test_bad_items_are_refused_by_name(item, names):
    with pytest.raises(ValueError) as error:
        MatchingConfig.parse_overrides([item])
    assert item in str(error.value) and names in str(error.value)


@pytest.mark.parametrize(
    "path",
    [("preprocess",), ("preprocess", "pyramid"), ("preprocess", "bev"), ("matching",), ()],
    ids=["preprocess", "pyramid", "bev", "matching", "top-level"],
)
def test_an_unknown_key_anywhere_in_a_stored_config_raises(path):
    from ugp_core.config import CONFIGS, UGPConfig

    stored = CONFIGS["compact"].to_dict()
    assert UGPConfig.from_dict(stored) == CONFIGS["compact"]
    section = stored
    for key in path:
        section = section[key]
    section["voxel_size_typo"] = 0.3
    with pytest.raises(ValueError, match="unknown keys.*voxel_size_typo"):
        UGPConfig.from_dict(stored)
