"""The ``drake-formation`` command: argument parsing and error reporting only.

One grammar: ``drake-formation COMMAND [SCENARIO] [--set KEY=VALUE ...]``,
where SCENARIO is a bundled scenario's name or a YAML file (``--scenario
NAME`` picks one of the file, or of the bundled ones if SCENARIO is omitted).
``--output`` is always a file, ``--output-dir`` always a folder.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback),
3 a run stopped early (its partial result is written), 130 interrupted.
"""

import os
import sys

from drake_formation.cli.commands import (
    command_animate,
    command_diagram,
    command_figures,
    command_list,
    command_simulate,
)
from drake_formation.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    PROG,
    InputError,
)
from drake_formation.cli.montecarlo import command_montecarlo
from drake_formation.cli.parser import make_parser
from drake_formation.model.formation import FormationError
from drake_formation.montecarlo import StudyError
from drake_formation.scenario import ScenarioError

COMMANDS = {
    "simulate": command_simulate,
    "list": command_list,
    "diagram": command_diagram,
    "figures": command_figures,
    "animate": command_animate,
    "montecarlo": command_montecarlo,
}


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ScenarioError, FormationError, InputError, StudyError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (`drake-formation list | head`): not an error.
        # Python would report the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:
        # E.g. the output disappearing or filling up while being written.
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
