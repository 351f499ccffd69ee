#!/usr/bin/env python3
"""The mocap bridge: ArmFrames from a recording or NatNet onto Zenoh.

``python services/bridge.py ARGS`` is ``throwopt bridge ARGS``. The program itself lives in
:mod:`throwopt.services.bridge`, inside the installed package (no top-level package of its own to
clash with others on a user's machine); this file is its entry point for a deployment that runs
the programs from a checkout, such as a systemd unit or a container's command.
"""

import sys

from throwopt.cli import main

if __name__ == "__main__":
    sys.exit(main(["bridge", *sys.argv[1:]]))
