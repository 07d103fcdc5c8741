"""Pieces every ``pmctl`` command shares: the parser class and the one-line error report."""

from __future__ import annotations

import argparse
import sys


class Parser(argparse.ArgumentParser):
    """Argument parser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def fail(exc):
    """Report ``exc`` as one line on stderr; the exit code for bad input."""
    print(f"pmctl: error: {exc}".splitlines()[0], file=sys.stderr)
    return 2
