"""``python3 -m evac``: the command line (run through ./run.sh)."""
import sys

try:
    from .cli import main
except KeyboardInterrupt:   # Ctrl-C while the modules load: one line, exit 130 (evac.cli.main's)
    print("\ninterrupted: nothing was run", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
