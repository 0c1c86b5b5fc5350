"""The run layer: training jobs on disk and reading them back.

Writing a run: ``runner`` (``run_training``: the loop around ``jaxtp.train``'s jitted iteration,
with a ``progress_fn(iteration, metrics)`` callback per iteration and seed), ``files`` (config.json, metrics.csv,
final.json, atomic writes), ``checkpoint`` (crash-safe checkpoints), ``lock`` (one writer per
run directory), ``signals`` (SIGINT/SIGTERM stop after the iteration), ``faults`` (the test-only
``JAXTP_FAULT`` switch, turned into explicit hooks by the runner) and ``progress`` (progress
callbacks for scripts). Reading a run: ``reader`` (``load_run``), which imports none of the
writer's modules but ``files`` and ``checkpoint``.

Nothing is imported here: import the module you need.
"""
