"""fjr-controller: the controller process on a CAN bus."""

import sys

from ..runtime.process import run_process


def main(argv=None) -> int:
    return run_process("controller", argv)


if __name__ == "__main__":
    sys.exit(main())
