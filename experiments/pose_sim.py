"""`follow experiment pose-sim`: placeholder until its issue lands."""
from follow.commands.common import not_implemented


def add_arguments(parser) -> None:
    parser.add_argument("rest", nargs="*", help="(not implemented yet)")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    return not_implemented("experiment pose-sim")
