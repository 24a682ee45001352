"""`ugp serve`: run the HTTP registration service (service.app) with uvicorn.

Every service setting comes from UGP_* environment variables (see docs/service.md); --model is a
shortcut for UGP_MODEL_PATH. With --workers > 1 each worker is a separate process with its own
model, cache and inference pool (the service is stateless, so they need no coordination).
"""

from __future__ import annotations

import argparse
import os

DEFAULT_HOST = "127.0.0.1"  # loopback unless asked: the container entry point passes 0.0.0.0
DEFAULT_PORT = 8000


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the HTTP registration service",
        description="Serve POST /register and the operational routes with uvicorn. "
        "Settings: UGP_* environment variables (docs/service.md).",
    )
    parser.add_argument(
        "--host", default=DEFAULT_HOST, help=f"bind address (default {DEFAULT_HOST})"
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT})"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes, each with its own model (default 1)",
    )
    parser.add_argument(
        "--model",
        default=None,
        help="ONNX model path (default: the bundled model; sets UGP_MODEL_PATH)",
    )
    parser.add_argument(
        "--log-level", default="info", choices=("critical", "error", "warning", "info", "debug")
    )
    parser.set_defaults(func=run)


def _log_config(level: str) -> dict:
    """uvicorn's logging config plus the service's own 'ugp' logger (applied in every worker)."""
    import copy

    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config["loggers"]["ugp"] = {"handlers": ["default"], "level": level.upper(), "propagate": False}
    return config


def run(args: argparse.Namespace) -> int:
    import uvicorn

    if args.workers < 1:
        raise SystemExit("ugp serve: --workers must be >= 1")
    if args.model is not None:
        # Through the environment so that every worker process builds the same settings.
        os.environ["UGP_MODEL_PATH"] = os.path.abspath(args.model)
    uvicorn.run(
        "service.app:create_app",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        log_level=args.log_level,
        log_config=_log_config(args.log_level),
    )
    return 0
