#!/usr/bin/env python
"""Why a learned policy is (not) robust to the control rotation: gains, stability margins,
saturation and J(γ) of every seed of saved runs, beside the LQR.

Examples::

    python scripts/rotation_analysis.py --run runs/quick
    python scripts/rotation_analysis.py --run results/quick/runs/stationary --label quick \\
        --run runs/r40 --label "quick, r = 40" --out docs/rotation --json

For the final state of every seed of each ``--run`` (and for the LQR on the first run's
episodes): the policy's gain ``du/dy`` at the 8 evaluation targets and along the 8 stationary
evaluation episodes (``k_x``, ``k_v``: restoring position and velocity gain; the LQR's are 3.16
and 1.50), the rotations at which its linearized closed loop with the task's three-step delay
loses stability (``jaxtp.stability``; the LQR's ±61°), the share of steps with a saturated
action at γ = 0, ±30, ±60, and J(γ) on ``--gammas`` (stationary targets) with the rotations
at which J first reaches 2·J(0). ``--json`` prints one object ``{"gammas", "runs": [{"label",
"run", "iteration", "seeds", "per_seed": [...], "lqr": {...}}]}``; ``--out DIR`` writes
``rotation.json``, ``rotation.csv`` (one row per seed), ``rotation.md`` (the table) and
``rotation.png``. ``--iteration N`` analyses the checkpoint of iteration N (one kept by
``train.py --keep``/``--checkpoint-every``, or a reproduction's snapshot) instead of the newest:
given once it applies to every run, given once per ``--run`` to each in turn (the same run may
be named twice, e.g. early and final).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jaxtp.cli import eval as eval_cli
from jaxtp.cli.common import ArgumentParser, add_debug_flag, json_text, print_json, run_main
from jaxtp.validation import ConfigError, check_existing_dir, check_int_range

DEFAULT_GAMMAS = ",".join(str(g) for g in range(-90, 91, 5))


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog="rotation_analysis.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run", action="append", required=True, metavar="DIR", help="a training run (repeatable)")
    p.add_argument(
        "--label", action="append", default=[], metavar="NAME", help="a name per --run (default: its folder)"
    )
    p.add_argument(
        "--iteration",
        type=int,
        action="append",
        default=[],
        metavar="N",
        help="analyse the checkpoint of iteration N (once for every run, or once per --run; default: the newest)",
    )
    p.add_argument("--gammas", default=DEFAULT_GAMMAS, metavar="LIST", help="rotations of J(γ), degrees, with 0")
    p.add_argument("--out", metavar="DIR", help="write rotation.json, rotation.csv, rotation.md and rotation.png")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_debug_flag(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(eval_cli.join_negative_values(sys.argv[1:] if argv is None else argv))
    runs = [check_existing_dir(r, "--run", must_hold="config.json", what="training run") for r in args.run]
    if args.label and len(args.label) != len(runs):
        raise ConfigError(f"give one --label per --run or none, got {len(args.label)} for {len(runs)} runs")
    for label in args.label:
        if not label.strip() or "\n" in label or "|" in label:
            raise ConfigError(f"--label must be a non-empty name on one line without '|', got {label!r}")
    labels = args.label or [r.name for r in runs]
    for it in args.iteration:
        check_int_range("--iteration", it, 0)
    if len(args.iteration) not in (0, 1, len(runs)):
        raise ConfigError(
            f"give --iteration once, once per --run or not at all, got {len(args.iteration)} for {len(runs)} runs"
        )
    iterations = args.iteration * len(runs) if len(args.iteration) == 1 else (args.iteration or [None] * len(runs))
    gammas = eval_cli.parse_gammas(args.gammas, "--gammas")
    if 0.0 not in gammas.tolist() or len(set(gammas.tolist())) != len(gammas):
        raise ConfigError(f"--gammas must be distinct and include 0, got {args.gammas!r}")
    out = None
    if args.out is not None:
        from jaxtp.report.tables import ensure_out_dir

        out = ensure_out_dir(args.out)

    from jaxtp.report import rotation_analysis as ra
    from jaxtp.report import rotation_figure as rf

    results = [ra.analyze_run(r, gammas.tolist(), it) for r, it in zip(runs, iterations)]
    payload = {"gammas": results[0]["gammas"], "runs": [{"label": lb, **r} for lb, r in zip(labels, results)]}
    if out is not None:
        (out / "rotation.json").write_text(json_text(payload, indent=1) + "\n")
        rf.write_table_csv(out / "rotation.csv", results, labels)
        (out / "rotation.md").write_text(rf.markdown_table(results, labels) + "\n")
        rf.plot(out / "rotation.png", results, labels)
    if args.json:
        print_json(payload)
    else:
        print(rf.markdown_table(results, labels))
    return 0


if __name__ == "__main__":
    run_main(main)
