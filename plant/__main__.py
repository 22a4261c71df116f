"""`python -m zenfdi.plant` is `zenfdi plant`."""

import sys

from zenfdi.cli import main

sys.exit(main(["plant", *sys.argv[1:]]))
