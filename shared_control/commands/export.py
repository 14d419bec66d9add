"""Export a study's results store to CSV and/or Parquet: one row per trial, one column per metric.

DB is a store, e.g. logs/studies/demo/results.sqlite. One row per trial: its condition (gain mode,
operator, sweep values, seed), status and reason, wall time, code version and one column per metric
(shared_control/study/export.py). --format csv, parquet or csv,parquet (default: both); files
results.csv / results.parquet go to --out (default: the database's folder). An older store is
migrated first; a file that is not a store is refused.
"""

from __future__ import annotations

import argparse

COMMAND = "export"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("db", help="results store (results.sqlite of a study)")
    parser.add_argument("--format", default="csv,parquet", help="csv, parquet or csv,parquet (default: %(default)s)")
    parser.add_argument("--out", default=None, help="folder for the files (default: the database's folder)")
    parser.add_argument("--study", default=None, help="only the trials of this study name")


def main(args: argparse.Namespace) -> int:
    from shared_control.study.export import export, parse_formats

    for path in export(args.db, parse_formats(args.format), args.out, args.study):
        print(path)
    return 0
