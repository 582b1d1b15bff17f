"""Postprocessing: tables and figures from run directories (CSV + run.json) only.

Never imports YADE, so it works on results from any machine. Modules:
``table2`` (the paper's Table 2: completion time per exit, policies A and B).
"""
