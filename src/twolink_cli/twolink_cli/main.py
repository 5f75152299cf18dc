"""``twolink``: the command-line tool. Each verb is a thin wrapper over the core."""
from __future__ import annotations

import sys

from twolink_cli.common import EXIT_USAGE
from twolink_cli.common import CliError
from twolink_cli.common import OneLineParser
from twolink_cli.verbs import bags
from twolink_cli.verbs import device
from twolink_cli.verbs import dynamics
from twolink_cli.verbs import experiment
from twolink_cli.verbs import identify
from twolink_cli.verbs import kinematics
from twolink_cli.verbs import params
from twolink_cli.verbs import simulate
from twolink_cli.verbs import tune
from twolink_cli.verbs import up
from twolink_cli.verbs import urdf
from twolink_core.errors import ParameterError
from twolink_core.errors import UnreachableError

VERB_MODULES = (kinematics, dynamics, params, up, bags, experiment, identify, simulate, tune,
                device, urdf)


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog='twolink', description='Two-link arm: model, graph, '
                           'experiments and analysis (see README.md).')
    subparsers = parser.add_subparsers(dest='verb', required=True, parser_class=OneLineParser)
    for module in VERB_MODULES:
        module.add_parsers(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CliError, ParameterError, UnreachableError, FileNotFoundError) as err:
        text = ' '.join(str(err).split())            # always one line
        sys.stderr.write(f'twolink {args.verb}: error: {text}\n')
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
