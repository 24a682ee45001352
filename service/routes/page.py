"""The web page: GET / (service/static/index.html), its assets and the bundled sample pair.

Public like /docs: the page, its scripts and the sample hold no data; the page sends the API key
the user types with its own requests. Every file gets a literal route, listed when the module
loads, so the metrics' route label stays a fixed set and no path reaches outside service/static.
"""

from __future__ import annotations

import functools
import html
from collections.abc import Callable
from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse

from ugp_core.assets import sample_pair
from ugp_core.config import DEFAULT_ESTIMATOR, ESTIMATORS, MatchingConfig
from ugp_core.io import SUPPORTED_FORMATS

# setuptools installs package data as plain files, so the Traversable is a real path.
STATIC_DIR = Path(str(files("service").joinpath("static")))
PAGE_NAME = "index.html"
MEDIA_TYPES = {
    ".js": "text/javascript",
    ".css": "text/css",
    ".md": "text/plain",
    "": "text/plain",  # LICENSE
}

router = APIRouter(include_in_schema=False)


@functools.cache
def page_html() -> str:
    """index.html with the choices that ugp_core owns filled in (one source of truth)."""
    estimators = "".join(
        f'<option value="{html.escape(name)}"{" selected" if name == DEFAULT_ESTIMATOR else ""}>'
        f"{html.escape(name)}</option>"
        for name in ESTIMATORS
    )
    formats = "".join(
        f'<option value="{html.escape(name)}">{html.escape(name)}</option>'
        for name in SUPPORTED_FORMATS
    )
    return (
        (STATIC_DIR / PAGE_NAME)
        .read_text(encoding="utf-8")
        .replace("<!--ESTIMATOR_OPTIONS-->", estimators)
        .replace("<!--FORMAT_OPTIONS-->", formats)
        .replace("__INLIER_RADIUS_M__", str(MatchingConfig().acceptance_radius))
    )


@router.get("/", response_class=HTMLResponse)
def page() -> HTMLResponse:
    return HTMLResponse(page_html())


@router.get("/sample/pair.json")
def sample() -> JSONResponse:
    """The sample pair's files and true transform, so the page can show the answer's error."""
    pair = sample_pair()
    return JSONResponse(
        {
            "source": "/sample/source.bin",
            "target": "/sample/target.bin",
            "transform": pair.transform.tolist(),
            "description": pair.description,
        }
    )


def _serve(path: Path, media_type: str) -> Callable[[], FileResponse]:
    def endpoint() -> FileResponse:
        return FileResponse(path, media_type=media_type)

    return endpoint


def _add_file_routes() -> None:
    for path in sorted(STATIC_DIR.rglob("*")):
        if path.is_file() and path.name != PAGE_NAME:
            url = "/static/" + path.relative_to(STATIC_DIR).as_posix()
            router.add_api_route(url, _serve(path, MEDIA_TYPES[path.suffix]), methods=["GET"])
    sample = sample_pair()
    for part, path in (("source", sample.source), ("target", sample.target)):
        router.add_api_route(
            f"/sample/{part}.bin", _serve(path, "application/octet-stream"), methods=["GET"]
        )


_add_file_routes()
