"""`ugp eval`: the paper's tables and plots on a KITTI-layout folder (real or simulated).

    ugp eval --data ROOT --protocol cross-distance --out eval/cross-distance
    ugp eval --data ROOT --protocol noise --distances 10 20 --max-pairs 50 --out eval/noise

Writes OUT/pairs.jsonl (one record a pair, resumable), OUT/table.md and OUT/table.json (with the
ok precision / recall table), OUT/recall_vs_rre.png, OUT/recall_vs_rte.png,
OUT/error_histograms.png and OUT/reliability.png, and prints the table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ugp_core.commands.batch import add_registrar_options, registrar_spec

# The keys of ugp_core.evaluation.protocols.PROTOCOLS, spelled out so `--help` needs no numpy.
PROTOCOL_NAMES = ("cross-distance", "cross-sensor", "noise", "sparse", "real-scan", "estimator")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="evaluate on a dataset with one of the paper's protocols",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--data",
        required=True,
        help="a KITTI-layout root, a folder of them per sensor (ugp dataset), a nuScenes "
        "folder, or a scan folder of your own drive (poses.txt + scans/, see docs/evaluation.md)",
    )
    parser.add_argument("--protocol", required=True, choices=PROTOCOL_NAMES)
    parser.add_argument(
        "--distances",
        type=float,
        nargs="+",
        default=None,
        help="distance splits in m (default: the protocol's, 10 20 30 40 or 10)",
    )
    parser.add_argument(
        "--sequences",
        nargs="+",
        default=None,
        help="test sequences / nuScenes scenes (default: the test split, see docs/evaluation.md)",
    )
    parser.add_argument(
        "--sensor",
        default=None,
        help="which sensor's data when --data holds several (not cross-sensor)",
    )
    parser.add_argument(
        "--max-pairs",
        type=int,
        default=None,
        help="at most N pairs per row and split, evenly spaced",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_registrar_options(parser, with_estimator=False)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ugp_core.batch.results import ResultsFile
    from ugp_core.evaluation.datasets import open_test_data
    from ugp_core.evaluation.protocols import PROTOCOLS
    from ugp_core.evaluation.report import write_report
    from ugp_core.evaluation.runner import PIR_NOTE, EvaluationConfig, ProtocolEvaluation

    protocol = PROTOCOLS[args.protocol]
    data = Path(args.data)
    distances = tuple(args.distances) if args.distances else protocol.distances
    try:
        test_data = open_test_data(data, args.sequences)
        registrar = registrar_spec(args).build()
        config = EvaluationConfig(distances=distances, max_pairs=args.max_pairs)
        evaluation = ProtocolEvaluation(registrar, protocol, test_data, config, sensor=args.sensor)
    except (FileNotFoundError, KeyError, ValueError) as exc:
        print(f"ugp eval: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    results_path = out / "pairs.jsonl"
    finished = len(ResultsFile(results_path).load())
    if finished:
        # Records do not name their model: say so before keeping them under the current one.
        print(
            f"ugp eval: resuming onto {finished} finished records in {results_path}; they are "
            "kept as they are (use a fresh --out for another model or export)",
            file=sys.stderr,
        )
    records = evaluation.run(results_path, progress=not args.no_progress)
    metadata = dict(getattr(registrar, "metadata", {}) or {})
    used = [
        data
        for data in test_data.values()
        if any(chosen is data for chosen in evaluation.data.values())
    ]
    described = "; ".join(
        f"{data.name} ({data.sensor}: {', '.join(sequence.name for sequence in data.sequences)})"
        for data in used
    )
    title = f"{protocol.title} on {described}"
    if args.protocol == "cross-sensor" and "sensor" in metadata:
        title += f"; model trained on {metadata['sensor']}"
    # Rows are the conditions with data (cross-sensor: the sensors present); the rest are named.
    rows = [
        condition.label
        for condition in protocol.conditions
        if evaluation.data[condition.label] is not None
    ]
    missing = [label for label, chosen in evaluation.data.items() if chosen is None]
    notes = [f"no test data under {data} for: {', '.join(missing)}"] if missing else []
    notes += [
        f"{count} pairs at {distance:g} m left out: their ground truth failed the ICP pose check"
        for distance, count in evaluation.dropped_pairs.items()
        if count
    ]
    if all(record.get("pir") is None for record in records):
        notes.append(PIR_NOTE)
    table, paths = write_report(
        records,
        rows,
        distances,
        title,
        out,
        notes,
        metadata={"protocol": args.protocol, "data": str(data), "model": _json_metadata(metadata)},
    )
    print((out / "table.md").read_text(), end="")
    print(f"wrote {', '.join(str(path) for path in paths)}")
    return 0


def _json_metadata(metadata: dict) -> dict:
    """Model metadata restricted to JSON-representable values (numpy arrays become lists)."""
    import json

    from ugp_core.pipeline.model_metadata import json_safe

    converted = json_safe(metadata)
    json.dumps(converted)  # fail here, not half-way through writing table.json
    return converted
