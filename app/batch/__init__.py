"""``handover-studio batch``: one command (``track``, ``pose`` or ``eval``) over many recordings.

One concern a module:

- :mod:`.jobs`: the recordings a batch runs (folders expanded), one job each, and running one job in a
  worker: the single command itself, into a temporary folder renamed when it completed;
- :mod:`.engines`: where the jobs run: ``local`` (a process pool) or ``ray`` (one Ray task a job);
- :mod:`.progress`: done, failed and running recordings with an ETA;
- :mod:`.summary`: ``summary.csv`` / ``summary.json`` (a row a recording) and the tables ``eval`` writes,
  over the whole set;
- :mod:`.run`: one batch, start to end (resume, a failure recorded and passed, Ctrl-C).
"""
