"""`ugp eval`: the paper's tables and plots on a KITTI-layout folder (real or simulated).

    ugp eval --data ROOT --protocol cross-distance --out eval/cross-distance
    ugp eval --data ROOT --protocol noise --distances 10 20 --max-pairs 50 --out eval/noise

Writes OUT/pairs.jsonl (one record a pair, resumable), OUT/table.md, OUT/table.json,
OUT/recall_vs_rre.png, OUT/recall_vs_rte.png and OUT/error_histograms.png, and prints the table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ugp_core.commands.batch import add_registrar_options, registrar_spec

PROTOCOL_NAMES = ("cross-distance", "cross-sensor", "noise", "sparse", "estimator")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval", help="evaluate on a dataset with one of the paper's protocols", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--data", required=True, help="KITTI-layout root (ROOT/sequences, ROOT/poses)")
    parser.add_argument("--protocol", required=True, choices=PROTOCOL_NAMES)
    parser.add_argument("--distances", type=float, nargs="+", default=None,
                        help="distance splits in m (default: the protocol's, 10 20 30 40 or 10)")
    parser.add_argument("--sequences", nargs="+", default=None,
                        help="test sequences (default: 08 09 10 where present, else all with poses)")
    parser.add_argument("--max-pairs", type=int, default=None, help="at most N pairs per row and split, evenly spaced")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_registrar_options(parser, with_estimator=False)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ugp_core.evaluation.protocols import PROTOCOLS, available_sequences, default_test_sequences
    from ugp_core.evaluation.report import write_report
    from ugp_core.evaluation.runner import PIR_NOTE, EvaluationConfig, ProtocolEvaluation

    protocol = PROTOCOLS[args.protocol]
    data = Path(args.data)
    sequences = args.sequences or default_test_sequences(data)
    missing = sorted(set(sequences) - set(available_sequences(data)))
    if not sequences or missing:
        print(f"ugp eval: {data}: no sequences with poses named {missing or 'at all'}", file=sys.stderr)
        return 2
    distances = tuple(args.distances) if args.distances else protocol.distances
    registrar = registrar_spec(args).build()
    evaluation = ProtocolEvaluation(
        registrar, protocol, data, sequences, EvaluationConfig(distances=distances, max_pairs=args.max_pairs)
    )
    out = Path(args.out)
    records = evaluation.run(out / "pairs.jsonl", progress=not args.no_progress)
    metadata = dict(getattr(registrar, "metadata", {}) or {})
    title = f"{protocol.title} on {data.name} (sequences {', '.join(sequences)})"
    if args.protocol == "cross-sensor" and "sensor" in metadata:
        title += f"; model trained on {metadata['sensor']}"
    notes = [PIR_NOTE] if all(record.get("pir") is None for record in records) else []
    table, paths = write_report(
        records, [condition.label for condition in protocol.conditions], distances, title, out, notes,
        metadata={"protocol": args.protocol, "sequences": sequences, "model": _json_metadata(metadata)},
    )
    print((out / "table.md").read_text(), end="")
    print(f"wrote {', '.join(str(path) for path in paths)}")
    return 0


def _json_metadata(metadata: dict) -> dict:
    """Model metadata restricted to JSON-representable values (numpy arrays become lists)."""
    import json

    import numpy as np

    def convert(value):
        if isinstance(value, dict):
            return {str(key): convert(item) for key, item in value.items()}
        if isinstance(value, (list, tuple)):
            return [convert(item) for item in value]
        if isinstance(value, (np.ndarray, np.generic)):
            return value.tolist()
        return value

    converted = convert(metadata)
    json.dumps(converted)  # fail here, not half-way through writing table.json
    return converted
