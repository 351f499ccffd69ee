"""``python -m throwopt.cli``: the same as the ``throwopt`` console script."""

import sys

from throwopt.cli import main

sys.exit(main())
