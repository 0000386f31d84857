"""fjr-emulator: the robot emulator process on a CAN bus."""

import sys

from ..runtime.process import run_process


def main(argv=None) -> int:
    return run_process("emulator", argv)


if __name__ == "__main__":
    sys.exit(main())
