"""`follow experiment controller-design`: the command of experiments/controller_design.py."""
from __future__ import annotations

import sys

from experiments import controller_design as cd
from follow.commands.common import emit_json


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def run(args) -> int:
    report = cd.design_report()
    print(cd.format_table(report), file=sys.stderr if args.json else sys.stdout)
    if args.json:
        emit_json(report)
    return 0
