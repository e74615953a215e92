"""The command line of a study made of a :class:`~usm_dyn.experiments.sweep.definition.Batch`: ``runs DIR``
makes the runs missing from ``DIR`` (the sweeps' runner), and one reader writes or prints what they show."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from usm_dyn.experiments.sweep.runner import run_batch


def batch_main(
    argv,
    prog: str,
    doc: str,
    study,
    budget_s: float,
    reader: str,
    reader_help: str,
    read: Callable[[argparse.Namespace], None],
    reader_options: Callable[[argparse.ArgumentParser], None] = lambda parser: None,
) -> None:
    """Parse ``argv`` and run the study's ``runs`` command or its reader.

    Args:
        argv: The arguments (None: the process's).
        prog: The command's name (``python -m ...``).
        doc: Its description (the study module's docstring).
        study: The study's :class:`~usm_dyn.experiments.sweep.definition.Batch`.
        budget_s: The default wall-time budget of one run [s].
        reader: The reader's command name (``table``, ``page``); it takes ``DIR``.
        reader_help: Its help line.
        read: What it does with the parsed arguments.
        reader_options: Adds the reader's own options to its parser.
    """
    parser = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    runs = sub.add_parser("runs", help="make the runs missing from DIR")
    runs.add_argument("dir")
    runs.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    runs.add_argument("--budget", type=float, default=budget_s, help="wall-time budget of each run [s]")
    reading = sub.add_parser(reader, help=reader_help)
    reading.add_argument("dir")
    reader_options(reading)
    args = parser.parse_args(argv)
    if args.command == "runs":
        run_batch(study, args.dir, jobs=args.jobs, budget_s=args.budget)
    else:
        read(args)
