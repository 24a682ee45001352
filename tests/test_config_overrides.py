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
