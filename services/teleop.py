#!/usr/bin/env python3
"""The headless teleop client: detection, blending and the CAN output.

``python services/teleop.py ARGS`` is ``throwopt teleop ARGS``. The program itself lives in
:mod:`throwopt.services.teleop`, inside the installed package (no top-level package of its own to
clash with others on a user's machine); this file is its entry point for a deployment that runs
the programs from a checkout, such as a systemd unit or a container's command.
"""

import sys

from throwopt.cli import main

if __name__ == "__main__":
    sys.exit(main(["teleop", *sys.argv[1:]]))
