"""Postprocessing: tables and figures from run directories (CSV + run.json) only.

Never imports YADE or a workflow, so it works on results from any machine; runs are read
through evac.run.rundir (find_runs, read_run, scene_of). Modules: ``table2`` (the paper's
Table 2: completion time per exit, policies A and B), ``fig6`` (completion time against
the sign threshold), ``fig9`` and ``animate`` (pictures of runs), ``sign_activity``,
``speed_accuracy`` (./run.sh study), ``tables`` (Markdown tables and number formats of
every report).
"""
