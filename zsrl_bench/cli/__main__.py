"""``python -m zsrl_bench.cli <command> key=value ...`` (what local grid workers run)."""

import sys

from zsrl_bench.cli.app import main

sys.exit(main())
