"""Format names and their detection from file names."""

from __future__ import annotations

import os

from ugp_core.io.errors import PointCloudFormatError

SUPPORTED_FORMATS: tuple[str, ...] = ("bin", "npy", "pcd", "ply", "las", "laz")

_EXPECTED_EXTENSIONS = ", ".join("." + fmt for fmt in SUPPORTED_FORMATS)


def format_from_name(name: str | os.PathLike) -> str:
    """Format of a file from its extension (case-insensitive), e.g. ``"scan.PCD" -> "pcd"``.

    Raises PointCloudFormatError naming the file when the extension is not supported.
    """
    text = os.fspath(name)
    extension = os.path.splitext(text)[1].lower().lstrip(".")
    if extension not in SUPPORTED_FORMATS:
        shown = f"'.{extension}'" if extension else "no extension"
        raise PointCloudFormatError.build(
            text, f"unknown point-cloud file extension ({shown})", f"one of {_EXPECTED_EXTENSIONS}"
        )
    return extension


def normalize_format(format: str, source: str) -> str:
    """Canonical format name for a user-given ``format`` (``"PCD"``, ``".pcd"`` -> ``"pcd"``)."""
    canonical = format.lower().lstrip(".")
    if canonical not in SUPPORTED_FORMATS:
        raise PointCloudFormatError.build(
            source, f"unknown format {format!r}", f"one of {', '.join(SUPPORTED_FORMATS)}"
        )
    return canonical
