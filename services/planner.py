#!/usr/bin/env python3
"""The planner service: a Zenoh queryable on throwopt/v1/plan.

``python services/planner.py ARGS`` is ``throwopt serve planner ARGS``. The program itself lives in
:mod:`throwopt.services.planner`, inside the installed package (no top-level package of its own to
clash with others on a user's machine); this file is its entry point for a deployment that runs
the programs from a checkout, such as a systemd unit or a container's command.
"""

import sys

from throwopt.cli import main

if __name__ == "__main__":
    sys.exit(main(["serve", "planner", *sys.argv[1:]]))
