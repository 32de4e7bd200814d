import sys

from .cli import main

sys.exit(main(["fmu", *sys.argv[1:]]))
