"""``python -m habitbench_cli``: the ``habitbench`` command."""

import sys

from habitbench_cli import main

sys.exit(main())
