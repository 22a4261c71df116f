"""`python -m zenfdi.agents` is `zenfdi agent`."""

import sys

from zenfdi.cli import main

sys.exit(main(["agent", *sys.argv[1:]]))
