"""`python -m sitl`: the plant process alone (what `quadsitl plant` runs)."""

import sys

from quadsitl.process import module_main
from sitl import main

sys.exit(module_main("quadsitl plant", main))
