"""``python3 -m evac``: the command line (run through ./run.sh). Ctrl-C at any moment gives one
line and exit 130 (evac.cli.main answers it once running): while the modules load (held until
they have, evac/interrupts.py; ./run.sh starts Python with SIGINT ignored until the handler
below is set), and while the interpreter shuts down, where Python would restore SIGINT's
default action and die of it silently."""
import signal
import sys

from .interrupts import sigint_held

_sigint: list[int] = []


def _note_sigint(signum, frame):
    """Python's own answer to Ctrl-C (KeyboardInterrupt), noting that it came."""
    _sigint.append(signum)
    raise KeyboardInterrupt


try:
    with sigint_held():
        signal.signal(signal.SIGINT, _note_sigint)
        from .cli import main
    code = main()
except (KeyboardInterrupt, ImportError) as exc:
    if not isinstance(exc, KeyboardInterrupt) and not _sigint:
        raise
    print("\ninterrupted: nothing was run", file=sys.stderr)
    code = 130
finally:
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the work is done: the shutdown is not interrupted
sys.exit(code)
