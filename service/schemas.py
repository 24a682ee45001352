"""The HTTP contract: request and response bodies (pydantic v2), each field with an example.

These models generate /openapi.json, validate JSON requests, and shape every answer, so the page
at /docs is the contract clients code against.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from pydantic.json_schema import SkipJsonSchema

from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS
from ugp_core.io import SUPPORTED_FORMATS

FormatName = Literal[SUPPORTED_FORMATS]  # type: ignore[valid-type]  # one source of truth: ugp_core.io
Estimator = Literal[ESTIMATORS]  # type: ignore[valid-type]

# Clouds must be in a local frame (sensor, or a map tile's origin): float32 resolves 1 cm only up
# to about 1e5 m, and coordinates far beyond make the pose estimate numerically meaningless.
MAX_ABS_COORDINATE_M = 1e5
Coordinate = Annotated[
    float, Field(allow_inf_nan=False, ge=-MAX_ABS_COORDINATE_M, le=MAX_ABS_COORDINATE_M)
]
Point = tuple[Coordinate, Coordinate, Coordinate]

_EXAMPLE_POINTS = [[12.31, -4.02, -1.71], [12.52, -3.96, -1.70], [13.07, -3.51, -1.69]]
# The same three points seen from a sensor 5 m further along x (a distinct, valid target).
_EXAMPLE_TARGET_POINTS = [[7.31, -4.02, -1.71], [7.52, -3.96, -1.70], [8.07, -3.51, -1.69]]
_EXAMPLE_TRANSFORM = [
    [0.9962, -0.0872, 0.0, 4.98],
    [0.0872, 0.9962, 0.0, 0.31],
    [0.0, 0.0, 1.0, -0.02],
    [0.0, 0.0, 0.0, 1.0],
]

ESTIMATOR_FIELD = Field(
    default=DEFAULT_ESTIMATOR,
    description=(
        "Pose estimator on the point correspondences: 'ransac' (default; more robust with the"
        " bundled model), 'sc2' (second-order spatial compatibility) or 'lgr' (the paper's"
        " local-to-global registration). Tried first; when its answer is not ok the service's"
        " fallback chain tries the others (see attempts in the response)."
    ),
    examples=[DEFAULT_ESTIMATOR],
)
RETURN_CORRESPONDENCES_FIELD = Field(
    default=False,
    description="Include the point correspondences (source xyz, target xyz) in the response.",
    examples=[False],
)


class PointCloudIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    points: list[Point] = Field(
        description="The scan as [x, y, z] rows in metres, finite, |value| <= 1e5 (a local frame); "
        "between the model's minimum (see /v1/model min_points) and the service's UGP_MAX_POINTS "
        "points.",
        examples=[_EXAMPLE_POINTS],
    )


class RegisterJSONRequest(BaseModel):
    """application/json body of POST /register."""

    model_config = ConfigDict(extra="forbid")

    source: PointCloudIn = Field(
        description="The scan to move into the target's frame.",
        examples=[{"points": _EXAMPLE_POINTS}],
    )
    target: PointCloudIn = Field(
        description="The reference scan.", examples=[{"points": _EXAMPLE_TARGET_POINTS}]
    )
    estimator: Estimator = ESTIMATOR_FIELD
    return_correspondences: bool = RETURN_CORRESPONDENCES_FIELD


class RegisterMultipartRequest(BaseModel):
    """multipart/form-data body of POST /register (documentation of the form; parsed by
    service.parsing)."""

    source: bytes = Field(
        description="Source scan file: .bin (KITTI float32 x,y,z,i), .npy, .pcd, .ply, .las/.laz.",
        examples=["000000.bin"],
    )
    target: bytes = Field(
        description="Target scan file, same formats as source.", examples=["000001.bin"]
    )
    # A form field cannot be null: absent means "from the filename", so null is kept out of the
    # schema.
    format: FormatName | SkipJsonSchema[None] = Field(
        default=None,
        description=(
            "File format of both parts (bin, npy, pcd, ply, las, laz); unset: each part's "
            "filename extension."
        ),
        examples=["bin"],
    )
    estimator: Estimator = ESTIMATOR_FIELD
    return_correspondences: bool = RETURN_CORRESPONDENCES_FIELD


class ModelInfo(BaseModel):
    name: str = Field(description="Model name from the ONNX metadata.", examples=["ugp_compact"])
    version: str = Field(description="Model version from the ONNX metadata.", examples=["0.1.0"])


class CacheInfo(BaseModel):
    source_hit: bool = Field(
        description="The source encoding came from the encoding cache.", examples=[False]
    )
    target_hit: bool = Field(
        description="The target encoding came from the encoding cache.", examples=[True]
    )


class AttemptInfo(BaseModel):
    estimator: Estimator = Field(description="The estimator tried.", examples=["ransac"])
    hypothesis: int = Field(
        ge=0,
        description="0: on all correspondences; k: the k-th alternative hypothesis, estimated on "
        "the correspondences outside every earlier attempt's inliers.",
        examples=[0],
    )
    confidence: float = Field(
        ge=0.0,
        le=1.0,
        description="Its answer's calibrated confidence (that estimator's own calibration).",
        examples=[0.31],
    )
    ok: bool = Field(description="Its answer reached that estimator's threshold.", examples=[False])
    time_ms: float = Field(
        ge=0.0, description="Milliseconds of estimation, refinement and scoring.", examples=[61.4]
    )


Row3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[float], Field(min_length=4, max_length=4)]


class RegisterResponse(BaseModel):
    """The registration; the same object as `ugp register --json` plus rotation, translation, model,
    cache."""

    transform: Annotated[list[Row4], Field(min_length=4, max_length=4)] = Field(
        description=(
            "4x4 homogeneous rigid transform mapping source points into the target frame (target "
            "~= T @ source)."
        ),
        examples=[_EXAMPLE_TRANSFORM],
    )
    rotation: Annotated[list[Row3], Field(min_length=3, max_length=3)] = Field(
        description="The 3x3 rotation block of transform.",
        examples=[[row[:3] for row in _EXAMPLE_TRANSFORM[:3]]],
    )
    translation: Row3 = Field(
        description="The translation column of transform, metres.",
        examples=[[row[3] for row in _EXAMPLE_TRANSFORM[:3]]],
    )
    ok: bool = Field(
        description="The registration is trustworthy (calibrated on validation pairs).",
        examples=[True],
    )
    confidence: float = Field(
        ge=0.0, le=1.0, description="Calibrated confidence in [0, 1].", examples=[0.97]
    )
    inliers: int = Field(
        ge=0, description="Correspondences consistent with transform.", examples=[412]
    )
    num_correspondences: int = Field(
        ge=0, description="Point correspondences found.", examples=[1024]
    )
    timings_ms: dict[str, float] = Field(
        description="Milliseconds per pipeline stage of this request.",
        examples=[{"parse": 35.2, "encode_source": 210.4, "encode_target": 0.0, "match": 96.1}],
    )
    estimator: Estimator = Field(
        description="The estimator that produced transform: the requested one, or the fallback "
        "chain's best verified candidate when the requested one's answer was not ok.",
        examples=["sc2"],
    )
    hypothesis: int = Field(
        ge=0,
        description="0 when transform was estimated on all correspondences; k for the fallback "
        "chain's k-th alternative hypothesis (see attempts).",
        examples=[0],
    )
    attempts: list[AttemptInfo] = Field(
        description="The candidates tried, in order: the requested estimator, the alternative "
        "hypotheses, the other estimators (one entry when the first answer was ok or the "
        "fallback chain is off, UGP_FALLBACK); ends at the first ok answer or when "
        "UGP_FALLBACK_BUDGET_MS is spent.",
        examples=[
            [
                {
                    "estimator": "ransac",
                    "hypothesis": 0,
                    "confidence": 0.31,
                    "ok": False,
                    "time_ms": 61.4,
                },
                {
                    "estimator": "ransac",
                    "hypothesis": 1,
                    "confidence": 0.93,
                    "ok": True,
                    "time_ms": 97.0,
                },
            ]
        ],
    )
    refined: bool = Field(
        description="ICP refinement after the global estimate was applied (it kept or raised "
        "the overlap fitness).",
        examples=[True],
    )
    fitness: float = Field(
        ge=0.0,
        le=1.0,
        description="Share of the source's voxelised points within 0.6 m of a target point "
        "under transform.",
        examples=[0.52],
    )
    translation_conditioning: float = Field(
        ge=0.0,
        le=1.0,
        description="Smallest / largest translational eigenvalue of point-to-plane ICP's normal "
        "equations under transform: near 0, one direction (e.g. along a straight road) is barely "
        "constrained. Measured with refinement off too; part of the confidence.",
        examples=[0.31],
    )
    alignment_sharpness: float = Field(
        le=1.0,
        description="Share of fitness lost when the aligned source is shifted 1 m along that "
        "least constrained direction: near 0, the alignment is not locked along it (e.g. a "
        "straight road matched onto itself one stretch further on). Part of the confidence.",
        examples=[0.24],
    )
    facing_sharpness: float | None = Field(
        le=1.0,
        description="The same shift's loss of fit on the source surfaces facing that direction, "
        "measured when alignment_sharpness < 0.1 (null otherwise): below the model's gate (0.2 "
        "for the bundled one) nothing in the clouds pins the alignment along the road, and ok "
        "is false.",
        examples=[None],
    )
    corridor_shift: float = Field(
        description="Metres by which the corridor search moved the refined alignment along that "
        "least constrained direction, because its upright structure (poles, trunks, walls) "
        "overlapped the target's clearly better there; 0 when it did not move it.",
        examples=[0.0],
    )
    correspondences: list[Annotated[list[float], Field(min_length=6, max_length=6)]] | None = Field(
        default=None,
        description="Present when requested: rows [xs, ys, zs, xt, yt, zt].",
        examples=[[[12.31, -4.02, -1.71, 7.64, -4.47, -1.69]]],
    )
    model: ModelInfo = Field(
        description="The model that answered.",
        examples=[{"name": "ugp_compact", "version": "0.1.0"}],
    )
    cache: CacheInfo = Field(
        description="Whether each encoding was served from the cache.",
        examples=[{"source_hit": False, "target_hit": True}],
    )


class ErrorDetail(BaseModel):
    field: str = Field(
        description="What was wrong: a body path ('source.points.12.2'), a part ('target'), a "
        "header ('X-API-Key'), 'body', or 'service' for refusals that are not the client's fault.",
        examples=["source.points"],
    )
    problem: str = Field(description="What is wrong with it.", examples=["too few points: 2"])
    allowed: str = Field(description="What would be accepted.", examples=["at least 4 points"])


class ErrorResponse(BaseModel):
    """The body of every 4xx and 5xx answer."""

    error: ErrorDetail = Field(
        examples=[
            {
                "field": "source.points",
                "problem": "too few points: 2",
                "allowed": "at least 4 points",
            }
        ]
    )


class HealthResponse(BaseModel):
    status: Literal["ok"] = Field(description="The process is up.", examples=["ok"])


class ReadyResponse(BaseModel):
    ready: bool = Field(description="Model loaded and a warm-up inference done.", examples=[True])
    detail: str = Field(description="Why not ready, or 'ready'.", examples=["ready"])


class ModelResponse(BaseModel):
    name: str = Field(description="Model name.", examples=["ugp_compact"])
    version: str = Field(description="Model version.", examples=["0.1.0"])
    min_points: int = Field(
        description="Fewest points per cloud the pipeline accepts.", examples=[4]
    )
    max_points: int = Field(
        description="Most points per cloud this service accepts.", examples=[500000]
    )
    metadata: dict[str, Any] = Field(
        description="Everything stored with the model: config, training data, checkpoint hash, ...",
        examples=[{"name": "ugp_compact", "version": "0.1.0", "voxel_size": 0.3}],
    )


class PreviewMultipartRequest(BaseModel):
    """multipart/form-data body of POST /v1/preview (documentation only; service.preview parses)."""

    cloud: bytes = Field(
        description="One scan file, any format POST /register reads.", examples=["000000.pcd"]
    )
    format: FormatName | SkipJsonSchema[None] = Field(
        default=None,
        description="File format (bin, npy, pcd, ply, las, laz); unset: the filename's extension.",
        examples=["pcd"],
    )


class PreviewResponse(BaseModel):
    """A scan decoded by the service's readers, decimated for display (the web page's 3D view)."""

    points: list[Point] = Field(
        description="At most display_limit [x, y, z] rows in metres (every k-th point of the scan, "
        "rounded to the millimetre).",
        examples=[_EXAMPLE_POINTS],
    )
    num_points: int = Field(ge=1, description="Points in the whole scan.", examples=[121347])
    display_limit: int = Field(
        ge=1, description="Most rows this service returns in points.", examples=[60000]
    )
