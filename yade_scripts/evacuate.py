"""Run ONE line of a parameter table (yade-batch sets YADE_BATCH=table:line).

Run by yade-batch through the wrapper, never by the `yade` launcher (it opens a network
console on every interface: docs/yade_notes.md, Security):

    yade-batch --executable yade_scripts/evac-python TABLE yade_scripts/evacuate.py

or, simpler, `./run.sh sweep TABLE`. The line is read with YADE's readParamsFromTable
(every column has a default, unknown columns are an error; evac.workflows.sweep.table.column_defaults),
checked like `./run.sh simulate`, and run through evac into the run directory
$EVAC_SWEEP_DIR/<description> (default runs/<table name>/<description>). A line whose
run directory already holds its finished run exits at once. Exit code 0: completed or
timeout; 1: the run failed; 2: the line is broken.

`./run.sh sweep` may instead give it a line of a chunk table (YADE_BATCH=chunks:line,
written by the sweep): then it runs that chunk's lines of the parameter table one after
the other, YADE imported once, each line into its own run directory and log exactly as
above (evac.workflows.sweep.chunks.run_chunk; docs/sweep.md "Several lines per job").
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.realpath(__file__))))

from evac.workflows.sweep.chunks import run_job  # noqa: E402

sys.exit(run_job())
