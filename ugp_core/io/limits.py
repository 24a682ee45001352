"""Size limits a reader checks against what a file *declares*, before it allocates or decodes.

A header states how many points follow (npy shape, PLY element counts, LAS point count, PCD
POINTS and binary_compressed sizes). Those numbers are checked here first, so a 200-byte file
that claims 10^12 points is refused at once instead of reaching an allocation.
"""

from __future__ import annotations

from dataclasses import dataclass

from ugp_core.io.errors import PointCloudFormatError


class DeclaredSizeError(PointCloudFormatError):
    """A header declares more points or decoded bytes than the caller's limit allows.

    ``limit_name`` is "max_points" or "max_decoded_bytes" so a caller (the HTTP service) can name
    its own setting for it.
    """

    limit_name: str = ""


@dataclass(frozen=True)
class ReadLimits:
    """max_points: most points a cloud may declare; max_decoded_bytes: most bytes its data
    section may decode to (binary records, decompressed LZF). None: no limit of that kind."""

    max_points: int | None = None
    max_decoded_bytes: int | None = None


NO_LIMITS = ReadLimits()


def check_declared_points(count: int, limits: ReadLimits, source: str, what: str) -> None:
    """Refuse a declared point count above ``limits.max_points`` (what: e.g. "PCD POINTS")."""
    if limits.max_points is not None and count > limits.max_points:
        _raise(
            source,
            f"{what} declares {count} points",
            f"at most {limits.max_points} points",
            "max_points",
        )


def check_decoded_bytes(size: int, limits: ReadLimits, source: str, what: str) -> None:
    """Refuse a declared decoded size above ``limits.max_decoded_bytes``."""
    if limits.max_decoded_bytes is not None and size > limits.max_decoded_bytes:
        _raise(
            source,
            f"{what} declares {size} decoded bytes",
            f"at most {limits.max_decoded_bytes} decoded bytes",
            "max_decoded_bytes",
        )


def _raise(source: str, problem: str, expected: str, limit_name: str) -> None:
    error = DeclaredSizeError(
        f"{source}: {problem}; expected {expected}",
        field=source,
        problem=problem,
        allowed=expected,
    )
    error.limit_name = limit_name
    raise error


def truncated(
    source: str, what: str, available: int, needed: int, detail: str
) -> PointCloudFormatError:
    """The error for a data section shorter than its header declares (checked before reading)."""
    return PointCloudFormatError.build(
        source,
        f"truncated file: {what} has {available} bytes",
        f"{needed} bytes ({detail})",
    )
