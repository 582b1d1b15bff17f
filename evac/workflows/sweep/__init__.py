"""Parameter sweeps: ``./run.sh sweep`` and ``./run.sh fig6`` (docs/sweep.md).

One module per job, each importing only those above it in this list:

- :mod:`.table`       the parameter-table format: reading and checking a table as YADE
                      does, its columns and their kinds, :class:`~.table.TableLine`
- :mod:`.watch`       what both runners share while jobs run: a job log's end, progress
                      times, SIGTERM as an exception
- :mod:`.jobs`        one line, one run: :class:`~.jobs.LineJob`, ``build_job``,
                      ``run_state`` (resume), ``run_batch_line`` (a yade-batch job)
- :mod:`.chunks`      several lines per job: chunk tables, ``run_chunk`` (forked
                      children), ``run_job`` (what ``yade_scripts/evacuate.py`` runs)
- :mod:`.summary`     the sweep directory's state: ``plan_lines``, summary.csv, sweep.json
- :mod:`.yade_batch`  driving yade-batch: its private network namespace, ``job_command``,
                      ``run_batch``
- :mod:`.command`     ``run_sweep``, the command line (``register``); the only one that
                      imports :mod:`evac.workflows.cluster` (the Dask runner, which
                      imports the modules above, never this one)

This package file imports nothing, so that importing a lower module never pulls in the
command (or the cluster module).
"""
