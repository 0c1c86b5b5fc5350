"""The reproduction report (``scripts/reproduce.py``): one small module per job.

- ``runs_view``: the two training runs read back (final and early states, metrics);
- ``data``: every number the report shows (evaluations, predictions, sweeps, lower bound);
- ``claims``: the paper's claims decided from those numbers;
- ``learning_curves``, ``predictions``, ``trajectories``, ``gamma_plot``, ``lqr_states``,
  ``animation``: one figure (and the CSV behind it) each; ``canvas``: shared figure plumbing;
- ``markdown``: ``report.md``; ``build``: the whole report directory.
"""

from jaxtp.report.build import build_report
from jaxtp.report.data import Settings

__all__ = ["Settings", "build_report"]
