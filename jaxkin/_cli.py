"""The `jaxkin` command line."""

import sys


def main(argv=None) -> int:
    print("jaxkin: the command line is not written yet", file=sys.stderr)
    return 2
