"""Command-line pieces shared by the evaluation scripts (``scripts/evaluate_lqr.py`` and
``scripts/evaluate.py``): the common flags and their checks, running one controller on the
8-target task (and optionally a gamma sweep), the JSON payload, the text table and the files
written to ``--out`` (CSV and figures from ``jaxtp.report``).

Nothing here imports JAX at module level, so a script can reject bad input before paying for
the JAX import; the functions that evaluate or plot import it when called.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from jaxtp.cli.common import add_debug_flag
from jaxtp.report.gamma_plot import sweep_mean, write_sweep_csv
from jaxtp.report.tables import write_eval_csv
from jaxtp.validation import check_angle_deg, check_out_dir, check_seed, parse_float_list

if TYPE_CHECKING:
    from jaxtp.controller import Controller

VALUE_FLAGS = ("--gamma", "--gammas", "--action-map")
SWEEP_STEP_DEG = 15.0
MAX_GAMMAS = 1000  # one compiled sweep holds every angle's 16 episodes (~0.3 MB each)


def join_negative_values(argv: Sequence[str], flags: Sequence[str] = VALUE_FLAGS) -> list[str]:
    """``--gammas -90,0`` -> ``--gammas=-90,0`` so argparse does not read ``-90,0`` as a flag."""
    out, args, i = [], list(argv), 0
    while i < len(args):
        a = args[i]
        if a in flags and i + 1 < len(args) and args[i + 1].startswith("-") and not args[i + 1].startswith("--"):
            out.append(f"{a}={args[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def parse_gamma(text: str, name: str = "gamma") -> float:
    """One rotation in degrees from a string; ``ConfigError`` naming the value unless it is a
    finite float32 number within +-360 degrees (``jaxtp.validation.check_angle_deg``)."""
    return check_angle_deg(name, str(text))


def parse_gammas(text: str, name: str = "gammas") -> np.ndarray:
    """A comma-separated list of rotations in degrees (``"-90,0,45.5"``) as a float32 array
    ``[G]``, at most ``MAX_GAMMAS``. Raises ``ConfigError`` naming the bad item for empty lists,
    empty items, non-numbers and values ``parse_gamma`` refuses."""
    return np.asarray(parse_float_list(name, text, MAX_GAMMAS, check_angle_deg), dtype=np.float32)


def add_eval_arguments(
    p: argparse.ArgumentParser, seed_help: str = "PRNG seed (default 0)", seed_default: int | None = 0
) -> None:
    """``--gamma``, ``--no-noise``, ``--seed``, ``--sweep`` | ``--gammas``, ``--out``, ``--json``, ``--debug``."""
    p.add_argument("--gamma", default="0", metavar="DEG", help="control rotation in degrees (default 0)")
    add_action_map_argument(p)
    p.add_argument("--no-noise", action="store_true", help="switch off process and observation noise")
    p.add_argument("--seed", type=int, default=seed_default, help=seed_help)
    sweep = p.add_mutually_exclusive_group()
    sweep.add_argument("--sweep", action="store_true", help="also sweep gamma from -180 to 180 in 15 degree steps")
    sweep.add_argument("--gammas", metavar="LIST", help="also sweep exactly these comma-separated degrees")
    p.add_argument("--out", metavar="DIR", help="write CSV files and PNG plots to this folder")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of tables")
    add_debug_flag(p)


def add_action_map_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--action-map",
        metavar="m11,m12,m21,m22",
        default=None,
        help="a further 2x2 map of the control after the rotation, u' = clip(u) @ R(gamma) @ A, "
        "row by row (default: identity)",
    )


def parse_action_map(text: str | None, name: str = "--action-map") -> tuple | None:
    """``"m11,m12,m21,m22"`` -> ``((m11, m12), (m21, m22))`` (None stays None); ``ConfigError``
    naming the value unless it is four finite numbers of an invertible map."""
    if text is None:
        return None
    from jaxtp.validation import check_action_map, parse_matrix2x2

    arr = check_action_map(parse_matrix2x2(name, text), f"{name} {text!r}")
    return tuple(map(tuple, arr.tolist()))


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """The checked common flags. ``gammas`` is None without a sweep; ``seed`` may be None where
    the script has its own default key."""

    gamma: float
    gammas: np.ndarray | None
    sweep: bool
    noise: bool
    seed: int | None
    out_dir: Path | None
    json: bool
    action_map: tuple | None = None  # ((m11, m12), (m21, m22)); None: identity

    def perturb(self, env_params):
        """``env_params`` at rotation ``gamma`` and, when given, the ``--action-map``."""
        env_params = env_params.replace(rotation_deg=self.gamma)
        if self.action_map is not None:
            env_params = env_params.replace(action_map=np.asarray(self.action_map, np.float32))
        return env_params

    def prepare_out(self) -> None:
        """Create ``--out`` and prove it writable (before the evaluation, so no result is lost
        to an unwritable folder)."""
        if self.out_dir is not None:
            check_out_dir(self.out_dir, "--out", create=True)

    def sweep_gammas(self) -> np.ndarray | None:
        """The swept angles ``[G]`` float32 (``--sweep``: -180..180 in 15 degree steps), or None."""
        if self.sweep:
            n = int(round(360.0 / SWEEP_STEP_DEG))
            return np.asarray(np.linspace(-180.0, 180.0, n + 1), np.float32)  # as jaxtp.evaluate.sweep_gammas
        return self.gammas


def eval_options(args) -> EvalOptions:
    """Validate the common flags (before any JAX work; nothing is written: ``prepare_out``
    creates ``--out``); ``ConfigError`` names the bad value."""
    gamma = parse_gamma(args.gamma, "--gamma")
    gammas = parse_gammas(args.gammas, "--gammas") if args.gammas is not None else None
    seed = None if args.seed is None else check_seed("--seed", args.seed)
    out_dir = check_out_dir(args.out, "--out") if args.out is not None else None
    action_map = parse_action_map(args.action_map)
    return EvalOptions(gamma, gammas, bool(args.sweep), not args.no_noise, seed, out_dir, bool(args.json), action_map)


# ------------------------------------------------------------------------------------------
# JSON


def to_floats(array) -> list:
    """A (nested) list of Python floats from any array-like."""
    return np.asarray(array, dtype=np.float64).tolist()


def eval_result_to_json(result) -> dict:
    """``{"J": mean, "J_per_target": [8 floats]}`` from a ``jaxtp.evaluate.EvalResult``."""
    return {"J": float(np.asarray(result.J)), "J_per_target": to_floats(result.J_per_target)}


def sweep_to_json(gammas, sweep: Mapping[str, Any]) -> list[dict]:
    """``[{"gamma": g, "stationary": J, "moving": J}, ...]`` (mean J over targets)."""
    mean = sweep_mean(dict(sweep))
    return [
        {"gamma": float(g), "stationary": float(s), "moving": float(m)}
        for g, s, m in zip(np.asarray(gammas, np.float64), mean["stationary"], mean["moving"])
    ]


# ------------------------------------------------------------------------------------------
# Evaluating


@dataclasses.dataclass
class Evaluation:
    """One controller on the 8-target task: ``results`` ``{"stationary", "moving"}`` of
    ``EvalResult`` (host arrays); with a sweep, ``sweep`` ``{"stationary": [G, 8], "moving": [G, 8]}``."""

    results: dict
    gammas: np.ndarray | None = None
    sweep: dict | None = None

    def to_json(self) -> dict:
        out: dict[str, Any] = {
            "stationary": eval_result_to_json(self.results["stationary"]),
            "moving": eval_result_to_json(self.results["moving"]),
        }
        if self.sweep is not None:
            out["sweep"] = sweep_to_json(self.gammas, self.sweep)
        return out


def evaluate_controller(key, controller: Controller, ctrl_params, env_params, gammas=None) -> Evaluation:
    """Run ``controller`` on the 8 stationary and 8 moving episodes at ``env_params`` (its
    rotation), and on every angle of ``gammas`` when given, all with ``key``."""
    import jax

    from jaxtp import evaluate as ev

    both = jax.device_get(ev.evaluate_both(key, controller, ctrl_params, env_params))
    results = {"stationary": both["stationary"], "moving": both["moving"]}  # pytrees sort keys
    sweep = None
    if gammas is not None:
        sweep = jax.device_get(ev.gamma_sweep(key, controller, ctrl_params, env_params, gammas))
    return Evaluation(results, gammas, sweep)


def eval_angles() -> np.ndarray:
    from jaxtp import evaluate as ev
    from jaxtp.envs import targets as tg

    return np.asarray(tg.eval_angles_deg(ev.N_TARGETS))


# ------------------------------------------------------------------------------------------
# Text output


def results_table(columns: Mapping[str, Evaluation], angles) -> list[str]:
    """Lines of J per target and the mean, two columns (stationary, moving) per evaluation;
    then, when the evaluations hold a sweep, mean J per gamma. With a single evaluation the
    columns are headed ``J stationary`` / ``J moving``, else ``<label> stationary`` / ``... moving``."""
    labels = list(columns)
    if len(labels) == 1:
        heads = ["J stationary", "J moving"]
    else:
        heads = [f"{lab} {c}" for lab in labels for c in ("stationary", "moving")]
    widths = [max(len(h), 10) for h in heads]

    def row(first: str, second: str, values) -> str:
        return f"{first:>6}  {second:>6}  " + "  ".join(f"{v:>{w}.6f}" for v, w in zip(values, widths))

    lines = [f"{'target':>6}  {'angle':>6}  " + "  ".join(f"{h:>{w}}" for h, w in zip(heads, widths))]
    per_target = [np.asarray(ev.results[c].J_per_target) for ev in columns.values() for c in ("stationary", "moving")]
    for i, a in enumerate(np.asarray(angles)):
        lines.append(row(str(i), f"{a:.0f}", [p[i] for p in per_target]))
    means = [float(ev.results[c].J) for ev in columns.values() for c in ("stationary", "moving")]
    lines.append(row("mean", "", means))
    sweeps = [(ev.gammas, ev.sweep) for ev in columns.values() if ev.sweep is not None]
    if sweeps:
        gammas = np.asarray(sweeps[0][0], np.float64)
        cols = [sweep_mean(sweep)[c] for _, sweep in sweeps for c in ("stationary", "moving")]
        lines += ["", f"{'gamma':>7}  " + "  ".join(f"{h:>{w}}" for h, w in zip(heads, widths))]
        for g, *vals in zip(gammas, *cols):
            lines.append(f"{g:>7g}  " + "  ".join(f"{v:>{w}.6f}" for v, w in zip(vals, widths)))
    return lines


def print_written(paths, to_stderr: bool) -> None:
    import sys

    stream = sys.stderr if to_stderr else sys.stdout
    for path in paths:
        stream.write(f"wrote {path}\n")


# ------------------------------------------------------------------------------------------
# Files


def write_outputs(out_dir: Path, evaluations: Mapping[str, Evaluation], angles, title: str) -> list[Path]:
    """Into ``out_dir``: per evaluation (label -> Evaluation, the first is the main one)
    ``<prefix>eval.csv`` and, with a sweep, ``<prefix>sweep.csv``, where the prefix is empty for
    the first and ``<label lowercased>_`` for the others; ``trajectories.png`` (one panel per
    evaluation and condition) and, with a sweep, ``sweep.png`` (every evaluation's curves)."""
    from jaxtp.report.gamma_plot import plot_gamma_sweep
    from jaxtp.report.trajectories import plot_trajectories

    written = []
    panels: dict[str, Any] = {}
    curves = {}
    for k, (label, ev) in enumerate(evaluations.items()):
        prefix = "" if k == 0 else f"{label.lower()}_"
        written.append(write_eval_csv(out_dir / f"{prefix}eval.csv", ev.results, angles))
        if ev.sweep is not None:
            written.append(write_sweep_csv(out_dir / f"{prefix}sweep.csv", ev.gammas, ev.sweep))
            curves[label] = ev.sweep
        if len(evaluations) == 1:
            panels.update(ev.results)
        else:
            panels.update({f"{label} {c}": r for c, r in ev.results.items()})
    written.insert(1, plot_trajectories(out_dir / "trajectories.png", panels, title=title))
    if curves:
        written.append(plot_gamma_sweep(out_dir / "sweep.png", next(iter(evaluations.values())).gammas, curves))
    return written
