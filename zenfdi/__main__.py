import sys

from zenfdi.cli import main

sys.exit(main(program=True))
