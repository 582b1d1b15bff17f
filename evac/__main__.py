"""``python3 -m evac``: the command line (run through ./run.sh)."""
import sys

from .cli import main

sys.exit(main())
