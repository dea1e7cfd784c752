"""What train.py and eval.py share on their command lines."""

from __future__ import annotations

import argparse


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose refusals are one ``error:`` line on stderr and exit code 2,
    as the scripts' own refusals are (argparse prints its usage block first); ``--help``
    prints the usage as before."""

    def error(self, message: str):
        self.exit(2, f"error: {' '.join(message.split())} (see --help)\n")
