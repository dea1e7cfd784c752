"""What train.py and eval.py share on their command lines: one ``error:`` line per refusal."""

from __future__ import annotations

import argparse
import sys


def error_line(text: object) -> str:
    """``error: text`` on one line (each run of whitespace, newlines included, one space)."""
    return f"error: {' '.join(str(text).split())}"


def refuse(err: object) -> int:
    """One ``error:`` line on stderr (a KeyError's message without its quotes); exit code 2."""
    text = err.args[0] if isinstance(err, KeyError) and err.args else err
    print(error_line(text), file=sys.stderr)
    return 2


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose refusals are one ``error:`` line on stderr and exit code 2,
    as the scripts' own refusals are (argparse prints its usage block first); ``--help``
    prints the usage as before."""

    def error(self, message: str):
        self.exit(2, error_line(f"{message} (see --help)") + "\n")
