"""``bench-tracking``: the fast tracker, its ablations and OpenCV's trackers, side by side.

One concern a module:

- :mod:`.options`: what a run is asked to do, checked before anything runs;
- :mod:`.data`: the generated recordings (and ``--extra`` ones) with their ground truth, decoded;
- :mod:`.methods`: ours and the OpenCV peers, each run over one sequence from its first truth box;
- :mod:`.runs`: every method over every sequence, as one dict a run (saved with ``--json``, read back);
- :mod:`.stats`: the tables' aggregates and the paired differences between methods;
- :mod:`.paper`: the paper's Tables 1 and 2 as published;
- :mod:`.report`: the printed tables; :mod:`.targets`: the generated scenarios' targets;
- :mod:`.real_registry`, :mod:`.real_run`, :mod:`.real_report`: the real benchmark (labelled real
  sequences; ours, CSRT, KCF and NanoTrack from the same first box; a per-clip table and its targets);
- :mod:`.bench`: one bench run, start to end.
"""
