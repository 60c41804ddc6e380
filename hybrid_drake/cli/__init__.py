"""The ``hybrid-drake`` command line.

    hybrid-drake root-locus --scheme NAME[,NAME...]|all --theta1 DEG --theta2=START:STOP:STEPS ...
    hybrid-drake root-locus --robot NAME|FILE --joint NAME|INDEX --range=START:STOP:STEPS --at DEG,... ...
    hybrid-drake reproduce [--out DIR]
    hybrid-drake simulate --robot two-link --scheme NAME[,NAME...]|all --task wall-slide|approach|stretch ...
    hybrid-drake stability --robot two-link --scheme NAME[,NAME...]|all --task wall-slide --samples N ...
    hybrid-drake stability-map --robot NAME|FILE --scheme all --joints 1,2 --grid N [--gains FILE] ...
    hybrid-drake sweep --robot NAME|FILE --task wall-slide --scheme all --vary NAME=START:STOP[:log]:COUNT ... [--gains FILE]

Bad input — including an output path that cannot be written, and a run
larger than the limits below — ends with one line on stderr and exit status
2, before anything is computed or written.  Every file written is reported
as a ``wrote PATH`` line on stdout as it is written; progress goes to
stderr.  Every command hands all its outputs to one call of
``outputs.reserve`` before computing: two outputs on one path are refused,
the files are created (empty), the one sure test that they can be written,
and an output folder (sweep's, reproduce's) is locked, so a second command
writing into it is refused; a command that ends without writing a file (an
error, an interrupt) removes the empty files and folders it made.

Exit status (``EXIT_CODES``): 0 done; 1 a write failed after the checks
(disk full); 2 bad input; 3 a computation failed (a scheme with no
equilibrium, a sweep's runs or a map's cells that raised) — the rest was
reported and written; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM):
what had finished was written, no worker process is left.

The package holds the parsing and the printing: ``parser`` (formatters,
one-line errors, the shared options) and one module per command (or pair
of commands); what the commands do is ``hybrid_drake.application``'s.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from hybrid_drake.application.inputs import InputError
from hybrid_drake.cli.parser import (EXIT_BAD_INPUT, EXIT_CODES, EXIT_COMPUTATION_FAILED,  # noqa: F401
                                     CommandsEpilogFormatter, Parser, package_version)
from hybrid_drake.cli.root_locus import add_reproduce, add_root_locus
from hybrid_drake.cli.simulate import add_simulate
from hybrid_drake.cli.stability import add_stability, add_stability_map
from hybrid_drake.cli.sweep import add_sweep
from hybrid_drake.cli.tune import add_tune
from hybrid_drake.drake_messages import drake_failure, drake_messages
from hybrid_drake.outputs import release
from hybrid_drake.runs import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated, sigterm_raises, start_method


def make_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="hybrid-drake",
                    description="Hybrid position/force control in Drake (Fisher & Mujtaba 1991).",
                    formatter_class=CommandsEpilogFormatter,
                    epilog="Run 'hybrid-drake COMMAND --help' for a command's options.\n"
                           "exit status:\n" + "\n".join(f"  {code:<4} {meaning}" for code, meaning in EXIT_CODES))
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}",
                        help="print the installed version and exit")
    subparsers = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=Parser)
    add_root_locus(subparsers)
    add_reproduce(subparsers)
    add_simulate(subparsers)
    add_stability(subparsers)
    add_tune(subparsers)
    add_stability_map(subparsers)
    add_sweep(subparsers)
    return parser


def _run(argv: Sequence[str] | None) -> int:
    parser = make_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:          # --help, --version
        return done.code if isinstance(done.code, int) else 0
    if args.command is None:            # bare hybrid-drake: the list of commands
        parser.print_help()
        return 0
    start_method()                      # a bad $HYBRID_DRAKE_START_METHOD refused before any work
    return args.run(args)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        with drake_messages(), sigterm_raises():     # Drake's warnings, one line each (drake_messages)
            return _run(argv)
    except (InputError, ValueError) as error:
        print(f"hybrid-drake: error: {' '.join(str(error).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RuntimeError as error:       # Drake's C++ stopped a computation: its cause, one line
        print(f"hybrid-drake: error: {drake_failure(error)}", file=sys.stderr)
        return EXIT_COMPUTATION_FAILED
    except OSError as error:            # a write that fails after the checks (disk full, ...)
        print(f"hybrid-drake: error: {error.strerror or error}: {error.filename}", file=sys.stderr)
        return 1
    except Terminated:
        print("hybrid-drake: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("hybrid-drake: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        release()
