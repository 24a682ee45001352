"""`ugp batch`: register every pair of a manifest or a KITTI-layout sequence into a resumable JSONL.

    ugp batch pairs.csv --out results.jsonl
    ugp batch --sequence ROOT 08 --distance 10 --out results.jsonl --views-dir failed/
    ugp batch pairs.jsonl --server http://127.0.0.1:8000 --concurrency 4 --out results.jsonl
    ugp batch pairs.csv --ray [ADDRESS] --actors 8 --out results.jsonl

Rerunning the same command after a crash or Ctrl-C skips the pairs already in --out. Every
record field but `run` (timings, cache hits, worker) is deterministic; see docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import sys

from ugp_core.estimators import DEFAULT_ESTIMATOR, ESTIMATORS

LOCAL_RAY = "local"
EXIT_INTERRUPTED = 130


def add_registrar_options(parser: argparse.ArgumentParser, with_estimator: bool = True) -> None:
    """--model, --num-threads, --registrar-factory (+ --estimator); shared with eval and view."""
    parser.add_argument(
        "--model", default=None, help="ONNX model path (default: the bundled model)"
    )
    parser.add_argument(
        "--num-threads", type=int, default=None, help="onnxruntime threads (default: all cores)"
    )
    parser.add_argument(
        "--registrar-factory",
        default=None,
        metavar="MODULE:CALLABLE",
        help=(
            "build the registrar by calling this instead of loading --model (another model, or a "
            "test double)"
        ),
    )
    if with_estimator:
        parser.add_argument(
            "--estimator",
            default=DEFAULT_ESTIMATOR,
            choices=ESTIMATORS,
            help=f"pose estimator (default {DEFAULT_ESTIMATOR})",
        )


def registrar_spec(args: argparse.Namespace):
    from ugp_core.batch.registrar_spec import RegistrarSpec

    return RegistrarSpec(
        model_path=args.model, num_threads=args.num_threads, factory=args.registrar_factory
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "batch",
        help="register the pairs of a manifest or a sequence into a resumable JSONL",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "manifest",
        nargs="?",
        help="CSV or JSONL of source,target[,transform] (see docs/evaluation.md)",
    )
    parser.add_argument(
        "--sequence",
        nargs=2,
        metavar=("ROOT", "SEQ"),
        help="a KITTI-layout sequence instead of a manifest",
    )
    parser.add_argument(
        "--distance", type=float, default=10.0, help="pair distance (m) for --sequence (default 10)"
    )
    parser.add_argument(
        "--out", required=True, help="results JSONL (appended to; finished pairs are skipped)"
    )
    parser.add_argument(
        "--views-dir", default=None, help="write a BEV picture of each failed pair here"
    )
    parser.add_argument(
        "--server", default=None, metavar="URL", help="register through a running UGP service"
    )
    parser.add_argument(
        "--concurrency", type=int, default=4, help="requests in flight with --server (default 4)"
    )
    parser.add_argument(
        "--api-key", default=None, help="X-API-Key for --server (default: $UGP_API_KEY)"
    )
    parser.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL_RAY,
        default=None,
        metavar="ADDRESS",
        help="run on Ray: a local instance, or the cluster at ADDRESS (needs the 'ray' extra)",
    )
    parser.add_argument(
        "--actors", type=int, default=2, help="Ray actors, one registrar each (default 2)"
    )
    parser.add_argument(
        "--chunk-pairs", type=int, default=None, help="pairs per Ray task, contiguous (default 32)"
    )
    parser.add_argument(
        "--cache-mb",
        type=float,
        default=None,
        help="encoding cache per registrar, MiB (default 1024)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_registrar_options(parser)
    parser.set_defaults(func=run)


def _pairs(args: argparse.Namespace):
    from ugp_core.batch.manifest import read_manifest

    if (args.manifest is None) == (args.sequence is None):
        raise SystemExit("ugp batch: give either a MANIFEST or --sequence ROOT SEQ")
    if args.manifest is not None:
        return read_manifest(args.manifest), "all"
    from ugp_core.batch.sequence import sequence_pairs

    root, sequence = args.sequence
    return sequence_pairs(root, sequence, args.distance), args.distance


def _backend(args: argparse.Namespace):
    from ugp_core.batch.in_process import DEFAULT_CACHE_MB

    cache_mb = DEFAULT_CACHE_MB if args.cache_mb is None else args.cache_mb
    if args.server is not None and args.ray is not None:
        raise SystemExit("ugp batch: --server and --ray exclude each other")
    if args.server is not None:
        import os

        from ugp_core.batch.server_client import ServerBackend, ServerConfig

        api_key = args.api_key or os.environ.get("UGP_API_KEY") or None
        return ServerBackend(
            ServerConfig(url=args.server, concurrency=args.concurrency, api_key=api_key)
        )
    if args.ray is not None:
        from ugp_core.batch.ray_runner import DEFAULT_CHUNK_PAIRS, RayBackend, RayConfig

        config = RayConfig(
            address=None if args.ray == LOCAL_RAY else args.ray,
            actors=args.actors,
            chunk_pairs=args.chunk_pairs or DEFAULT_CHUNK_PAIRS,
            cache_mb=cache_mb,
        )
        return RayBackend(registrar_spec(args), config, estimator=args.estimator)
    from ugp_core.batch.in_process import InProcessBackend

    return InProcessBackend(
        registrar_spec(args).build(), estimator=args.estimator, cache_mb=cache_mb
    )


def run(args: argparse.Namespace) -> int:
    from ugp_core.batch.manifest import ManifestError
    from ugp_core.batch.results import ResultsFile, ResultsFileError
    from ugp_core.batch.runner import run_batch
    from ugp_core.batch.server_client import ServerError
    from ugp_core.batch.summary import render_summary

    try:
        pairs, split = _pairs(args)
    except (ManifestError, OSError, ValueError) as exc:
        print(f"ugp batch: {exc}", file=sys.stderr)
        return 2
    backend = _backend(args)
    try:
        outcome = run_batch(
            pairs, backend, args.out, views_dir=args.views_dir, progress=not args.no_progress
        )
    except KeyboardInterrupt:
        print(
            f"ugp batch: interrupted; finished pairs are in {args.out}, rerun the same command to "
            "resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except ServerError as exc:
        print(
            f"ugp batch: {exc}; finished pairs are in {args.out}, rerun to resume", file=sys.stderr
        )
        return 1
    except ResultsFileError as exc:
        print(f"ugp batch: {exc}", file=sys.stderr)
        return 2
    wanted = {pair.pair_id for pair in pairs}
    records = [
        record for pair_id, record in ResultsFile(args.out).load().items() if pair_id in wanted
    ]
    print(render_summary(records, outcome.skipped, outcome.written, split), end="")
    print(outcome.throughput())
    if outcome.views:
        print(f"pictures of {len(outcome.views)} failed pairs in {args.views_dir}")
    return 0
