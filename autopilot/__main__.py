"""`python -m autopilot`: the autopilot process alone (what `quadsitl autopilot` runs)."""

import sys

from autopilot import main
from quadsitl.process import module_main

sys.exit(module_main("quadsitl autopilot", main))
