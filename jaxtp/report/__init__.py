"""The reproduction report (``scripts/reproduce.py``) and the evaluation scripts' figures and CSV
files: one small module per job.

- ``runs_view``: the two training runs read back (final and early states of every seed, metrics);
- ``data``: every number the report shows (evaluations, predictions, sweeps; per seed, vmapped);
- ``optimum_numbers``: the open-loop optimum's certified bound and achieved J, the receding-horizon planner;
- ``numbers``: ``results.json``'s numbers, with per-seed values and their spread;
- ``claims``, ``claims_rotation``: the paper's claims decided from those numbers; ``claims_spread``:
  mean and min-max over seeds and the verdicts (holds / mixed / does not hold);
- ``learning_curves``, ``predictions``, ``trajectories``, ``gamma_plot``, ``lqr_states``,
  ``animation``: one figure (and the CSV behind it) each; ``canvas``: shared figure plumbing;
  ``tables``: output folders and CSV writing;
- ``markdown``: ``report.md``; ``build``: the whole report directory (``build_report``).

Nothing is imported here (``tables``, ``canvas`` and ``gamma_plot`` stay free of JAX for the
evaluation scripts): import the module you need.
"""
