"""`python -m zenfdi.orchestrator` is `zenfdi run`."""

import sys

from zenfdi.cli import main

sys.exit(main(["run", *sys.argv[1:]]))
