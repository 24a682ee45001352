"""The `ugp` command: a thin argparse front over the library.

Each subcommand lives in `ugp_core.commands.<name>` and exposes `add_parser(subparsers)`, which
registers its arguments and sets `func` to a callable taking the parsed namespace and returning an
exit code. Heavy imports (torch, onnxruntime, open3d) happen inside those callables, so
`ugp --help` stays fast and works with only the base install. A one-shot command may also set
`exit_at_once=True` (see main).
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from ugp_core import __version__

# Order is the order shown in `ugp --help`.
COMMAND_MODULES: tuple[str, ...] = (
    "serve",
    "simulate",
    "dataset",
    "train",
    "eval",
    "batch",
    "view",
    "export",
    "register",
    "sample",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ugp",
        description=(
            "LiDAR point-cloud registration with UGP (KPConv-FPN + BEV + progressive "
            "self-attention)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"ugp {__version__}")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"ugp_core.commands.{name}").add_parser(subparsers)
    return parser


def restore_ctrl_c() -> None:
    """Make Ctrl-C raise KeyboardInterrupt again when the parent started us with SIGINT ignored.

    A shell starts background jobs (`cmd &`, nohup) with SIGINT ignored, and Python then keeps it
    ignored; a run later brought to the foreground could not be stopped cleanly. Every command's
    Ctrl-C handling (training checkpoints, batch "rerun to resume") relies on the default."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: list[str] | None = None) -> int:
    """Run the command in argv (None: sys.argv, the `ugp` program itself) and return its exit
    code. As the program, a command that set `exit_at_once` ends the process as soon as it
    returns, its output flushed: the interpreter's teardown (unloading onnxruntime and the other
    native libraries) took 0.18-0.29 s after `ugp register` had printed its answer, on a loaded
    2-core host (measured while the KD-trees were still scipy's)."""
    restore_ctrl_c()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 0
    code = int(args.func(args) or 0)
    if argv is None and getattr(args, "exit_at_once", False):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
