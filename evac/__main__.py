"""``python3 -m evac``: the command line (run through ./run.sh)."""
import sys

try:
    from .cli import main
    code = main()
except KeyboardInterrupt:   # Ctrl-C while the modules load (evac.cli.main answers it once running)
    print("\ninterrupted: nothing was run", file=sys.stderr)
    code = 130
sys.exit(code)
