"""Typed, torch-free configuration of one UGP model: preprocessing + network + matching + losses.

A `UGPConfig` fully describes inference (it is stored in checkpoints and in ONNX metadata through
`to_dict()` / `from_dict()`), so a model file never needs out-of-band settings:

    preprocess  how a raw cloud becomes network input (voxel pyramid, BEV image, patches)
    model       network widths and switches (KPConv-FPN, BEV CNN, attention)
    matching    coarse-to-fine matching + LGR settings used at inference
    loss        ground-truth thresholds and loss hyper-parameters used in training

Named presets live in `CONFIGS` ("paper", "compact"); `get_config(name)` returns one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ugp_core.estimators import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.geometry import BEVConfig, PyramidConfig
from ugp_core.matching.sinkhorn import DEFAULT_TOLERANCE as SINKHORN_TOLERANCE

NUM_ENCODER_STAGES = 5  # the architecture (GeoTransformer KITTI KPConv-FPN) has exactly 5 stages


def _to_plain(value: Any) -> Any:
    """JSON-friendly copy: dataclasses -> dicts, tuples -> lists."""
    if dataclasses.is_dataclass(value):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    return value


def _check_keys(cls: type, data: dict[str, Any]) -> None:
    """Unknown keys raise: a checkpoint or model from a newer code version must not load silently
    wrong, least of all in preprocessing, which training and serving must share exactly."""
    unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown keys {sorted(unknown)}")


def _from_plain(cls: type, data: dict[str, Any]) -> Any:
    """Inverse of _to_plain for a flat dataclass whose sequence fields are tuples."""
    _check_keys(cls, data)
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**kwargs)


@dataclass(frozen=True)
class PreprocessConfig:
    """Numpy preprocessing of one cloud (ugp_core.preprocess.preprocess_cloud)."""

    pyramid: PyramidConfig = field(default_factory=PyramidConfig)
    bev: BEVConfig = field(default_factory=BEVConfig)
    max_points_per_node: int = 128  # fine (stage-1) points kept per superpoint patch
    # Horizontal crop radius (m) around the cloud's x/y median (~ the sensor of a LiDAR scan, in any
    # frame); None keeps everything. Far returns are few points but many sparse superpoints.
    max_range: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PreprocessConfig:
        _check_keys(cls, data)
        return cls(
            pyramid=_from_plain(PyramidConfig, data["pyramid"]),
            bev=_from_plain(BEVConfig, data["bev"]),
            max_points_per_node=int(data["max_points_per_node"]),
            max_range=data.get("max_range"),
        )


@dataclass(frozen=True)
class ModelConfig:
    """Network widths and ablation switches.

    Encoder stage widths follow GeoTransformer's KITTI KPConv-FPN: the first conv has `init_dim`
    channels, stage s (0-based) outputs `init_dim * 2**(s+1)`; residual blocks bottleneck to a
    quarter of their output width. Decoder: stage 3 -> 16*init_dim, stage 2 -> 8*init_dim, stage 1
    (fine level) -> `fine_dim`. KPConv radius of stage s comes from the pyramid (radius_scale x
    scale(s)) so the network can never disagree with its neighbour indices; sigma = sigma_scale x
    scale(s).
    """

    input_dim: int = 1  # constant-one input feature per point (GeoTransformer KITTI)
    kernel_size: int = 15  # KPConv kernel points, one of them at the centre
    sigma_scale: float = 2.0  # KPConv influence radius = sigma_scale * scale(s)
    init_dim: int = 64
    group_norm: int = 32  # GroupNorm groups in every KPConv/unary block
    fine_dim: int = 256  # dense (stage-1) feature width for point matching
    # BEV CNN: stem width, then one width per stage (each stage: max-pool 2x2 + residual block).
    use_bev: bool = True
    bev_stem_dim: int = 32
    bev_dims: tuple[int, ...] = (64, 128, 256)
    # Superpoint attention.
    hidden_dim: int = 128  # attention width (fused features are projected to it)
    num_heads: int = 4
    coarse_dim: int = 256  # superpoint feature width (L2-normalised) for coarse matching
    num_attention_layers: int = 3  # S: progressive self-attention layers
    progressive: bool = True  # False: vanilla global self-attention (ablation)
    cross_attention: bool = (
        False  # True: GeoTransformer self/cross blocks (ablation; couples clouds)
    )
    sigma_d: float = 4.8  # geometric embedding distance scale (m)
    sigma_a: float = 15.0  # geometric embedding angle scale (deg)
    angle_k: int = 3  # neighbours for triplet angles (needs >= angle_k + 1 superpoints)
    dustbin_init: float = 1.0  # initial learnable Sinkhorn dustbin score

    def __post_init__(self) -> None:
        smallest_bottleneck = self.init_dim // 2  # first residual block: 2*init_dim / 4
        for width in (self.init_dim, smallest_bottleneck):
            if width % self.group_norm:
                raise ValueError(f"width {width} not divisible by group_norm={self.group_norm}")
        if self.hidden_dim % self.num_heads:
            raise ValueError(
                f"hidden_dim {self.hidden_dim} not divisible by {self.num_heads} heads"
            )
        if self.hidden_dim % 2:
            raise ValueError("hidden_dim must be even (sinusoidal embedding uses sin/cos pairs)")
        if not 1 <= self.num_attention_layers:
            raise ValueError("num_attention_layers must be >= 1")
        if self.use_bev and not self.bev_dims:
            raise ValueError("use_bev needs at least one BEV stage")

    def encoder_dims(self) -> tuple[int, ...]:
        """Output width of each encoder stage s = 0..4: init_dim * 2**(s+1)."""
        return tuple(self.init_dim * 2 ** (s + 1) for s in range(NUM_ENCODER_STAGES))

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        return _from_plain(cls, data)


@dataclass(frozen=True)
class MatchingConfig:
    """Inference-time coarse-to-fine matching and LGR (ugp_core.matching)."""

    num_superpoint_correspondences: int = 256
    dual_normalization: bool = True
    sinkhorn_iterations: int = 100  # cap; with a tolerance each patch pair stops once converged
    # Early stop of each patch pair's Sinkhorn at this marginal error (exp(log plan) row/column
    # sums vs targets); None = always sinkhorn_iterations. Absent from older checkpoints.
    sinkhorn_tolerance: float | None = SINKHORN_TOLERANCE
    topk: int = 2  # mutual top-k point matches per patch pair
    mutual: bool = True
    confidence_threshold: float = 0.05
    acceptance_radius: float = 0.6  # LGR inlier radius (m)
    min_patch_correspondences: int = 3  # LGR: patches with fewer matches make no hypothesis
    lgr_refinement_steps: int = 5
    # Point-to-plane ICP on the fine points after the global estimate (ugp_core.pipeline.refine):
    # correspondence radii (m), coarse to fine, and the step cap per radius (0: no refinement).
    # Chosen on the simulated validation mix: (1.2, 0.6) takes RANSAC's median error at 10-40 m
    # from 0.2 deg / 0.08 m to 0.03 deg / 0.02 m; a third, wider radius changed nothing.
    refine_radii: tuple[float, ...] = (1.2, 0.6)
    refine_iterations: int = 10

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MatchingConfig:
        return _from_plain(cls, data)

    @classmethod
    def parse_overrides(cls, items: Sequence[str]) -> dict[str, Any]:
        """["topk=3", "sinkhorn_tolerance=none", ...] -> {field: value typed like its default}.
        Raises ValueError naming the item for an unknown field or an unparsable value."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        overrides: dict[str, Any] = {}
        for item in items:
            key, sep, text = item.partition("=")
            if not sep or key not in fields:
                raise ValueError(
                    f"matching override {item!r}: expected FIELD=VALUE, FIELD one of "
                    f"{sorted(fields)}"
                )
            default, optional = fields[key].default, "None" in str(fields[key].type)
            if default is dataclasses.MISSING:  # a value's type is read off the field's default
                raise TypeError(f"MatchingConfig.{key} needs a default to parse overrides")
            try:
                if optional and text.lower() == "none":
                    value: Any = None
                elif isinstance(default, bool):
                    value = {"true": True, "false": False}[text.lower()]
                else:
                    value = type(default)(text)
            except (KeyError, ValueError) as exc:
                raise ValueError(
                    f"matching override {item!r}: not a valid {type(default).__name__}"
                ) from exc
            overrides[key] = value
        return overrides


@dataclass(frozen=True)
class LossConfig:
    """Ground truth (ugp_core.model.supervision) and losses (GeoTransformer KITTI values)."""

    matching_radius: float = 0.6  # GT point pair: distance under the GT transform < this (m)
    positive_overlap: float = 0.1  # superpoint pair is positive above this patch overlap
    positive_margin: float = 0.1
    negative_margin: float = 1.4
    positive_optimal: float = 0.1
    negative_optimal: float = 1.4
    log_scale: float = 40.0
    num_fine_targets: int = 128  # GT superpoint pairs sampled for the training point-matching loss
    sinkhorn_iterations: int = 100  # training-time Sinkhorn iterations
    coarse_weight: float = 1.0
    fine_weight: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LossConfig:
        return _from_plain(cls, data)


@dataclass(frozen=True)
class UGPConfig:
    """Everything one model needs; the unit stored in checkpoints and ONNX metadata."""

    name: str
    description: str
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    loss: LossConfig = field(default_factory=LossConfig)

    def __post_init__(self) -> None:
        if self.preprocess.pyramid.num_stages != NUM_ENCODER_STAGES:
            raise ValueError(f"the encoder needs a {NUM_ENCODER_STAGES}-stage pyramid")
        bev = self.preprocess.bev
        if self.model.use_bev and bev.num_poolings != len(self.model.bev_dims):
            raise ValueError("BEV num_poolings (beta) must equal the number of BEV CNN stages")
        if bev.image_size % 2**bev.num_poolings:
            raise ValueError("BEV image_size must be divisible by 2**num_poolings (patch grid)")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "preprocess": self.preprocess.to_dict(),
            "model": self.model.to_dict(),
            "matching": self.matching.to_dict(),
            "loss": self.loss.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> UGPConfig:
        _check_keys(cls, data)
        return cls(
            name=data["name"],
            description=data["description"],
            preprocess=PreprocessConfig.from_dict(data["preprocess"]),
            model=ModelConfig.from_dict(data["model"]),
            matching=MatchingConfig.from_dict(data["matching"]),
            loss=LossConfig.from_dict(data["loss"]),
        )

    def replace(self, **sections: Any) -> UGPConfig:
        """Copy with whole sections or fields of `model` replaced, e.g.
        `cfg.replace(model={"progressive": False})` or `cfg.replace(name="x")`."""
        kwargs: dict[str, Any] = {}
        for key, value in sections.items():
            if isinstance(value, dict):
                value = dataclasses.replace(getattr(self, key), **value)
            kwargs[key] = value
        return dataclasses.replace(self, **kwargs)


# Neighbour limits: calibrate_neighbor_limits(percentile=80) on 32 simulated hdl64 training scans
# (data/sim/hdl64, 4 per train sequence), uncropped for "paper", cropped to 60 m for "compact".
PAPER_NEIGHBOR_LIMITS = (54, 58, 59, 57, 60)
COMPACT_NEIGHBOR_LIMITS = (57, 61, 63, 61, 64)

PAPER = UGPConfig(
    name="paper",
    description=(
        "Reference widths: GeoTransformer KITTI KPConv-FPN (init_dim 64, stage widths 128..2048, "
        "fine 256), 3 progressive self-attention layers 128 wide / 4 heads / 256 out, BEV CNN "
        "32-64-128-256, no range crop: 24.5 M parameters (the paper quotes ~27 M; its BEV CNN "
        "widths are not published). Trained on a GPU in the paper; too slow for 2 CPU cores."
    ),
    preprocess=PreprocessConfig(pyramid=PyramidConfig(neighbor_limits=PAPER_NEIGHBOR_LIMITS)),
)

COMPACT = UGPConfig(
    name="compact",
    description=(
        "Same architecture, widths for 2 CPU cores: init_dim 16 (stage widths 32..512), fine 64, "
        "attention 64 wide / 4 heads / 128 out, BEV CNN 8-16-16-32; 64-point patches, 64 sampled "
        "GT superpoint pairs per step; clouds cropped to 60 m around their x/y median. "
        "1.62 M parameters (6.5 MB float32). Measured with bench/bench_model_step.py --threads 1 "
        "on 6 simulated hdl64 training pairs at 10 m (stage-0 points 9.7k-25k, superpoints "
        "210-451): forward + loss + backward + Adam step 2.1-7.2 s, median 4.0 s of CPU per "
        "iteration on one core of the shared 2-core machine (wall ~= CPU at 1 thread). Cost grows "
        "with the point and superpoint counts (KPConv neighbourhoods, M^2 attention); halving "
        "every width (0.4 M parameters) measured 36-45 % less, e.g. 2.7 vs 4.9 s."
    ),
    preprocess=PreprocessConfig(
        pyramid=PyramidConfig(neighbor_limits=COMPACT_NEIGHBOR_LIMITS),
        max_points_per_node=64,
        max_range=60.0,
    ),
    model=ModelConfig(
        init_dim=16,
        group_norm=8,
        fine_dim=64,
        bev_stem_dim=8,
        bev_dims=(16, 16, 32),
        hidden_dim=64,
        num_heads=4,
        coarse_dim=128,
    ),
    # 512 superpoint matches (of ~250 x 250 candidate pairs) instead of GeoTransformer's 256: with
    # RANSAC on the shipped model, val split, 10/20/30-40 m: 28/9/7 registered vs 26/8/5 (of
    # 31/16/17 pairs); 768 and 1024 were no better. Exports of older checkpoints take it with
    # `ugp export --matching num_superpoint_correspondences=512`.
    matching=MatchingConfig(num_superpoint_correspondences=512),
    loss=LossConfig(num_fine_targets=64),
)

CONFIGS: dict[str, UGPConfig] = {c.name: c for c in (PAPER, COMPACT)}


def get_config(name: str) -> UGPConfig:
    """The named preset ("paper" or "compact")."""
    if name not in CONFIGS:
        raise KeyError(f"unknown config {name!r}; known: {sorted(CONFIGS)}")
    return CONFIGS[name]


__all__ = [
    "CONFIGS",
    "DEFAULT_ESTIMATOR",
    "ESTIMATORS",
    "COMPACT",
    "LossConfig",
    "MatchingConfig",
    "ModelConfig",
    "NUM_ENCODER_STAGES",
    "PAPER",
    "PreprocessConfig",
    "UGPConfig",
    "get_config",
]
