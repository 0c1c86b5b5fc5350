"""Small, reusable pieces for evaluation scripts: parsing gamma values, output folders, CSV,
JSON conversion of results and the two standard plots (J against gamma; the 8 trajectories).

Plots use matplotlib's object API with the Agg canvas (no pyplot, no global backend switch),
so they work headless and never open a window.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from jaxtp.validation import ConfigError

# ------------------------------------------------------------------------------------------
# Parsing user input


def parse_gamma(text: str, name: str = "gamma") -> float:
    """One rotation in degrees from a string; raises ``ConfigError`` naming the value unless it
    is a finite number."""
    raw = str(text).strip()
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"{name} must be a number of degrees, got {text!r}") from None
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number of degrees, got {text!r}")
    return value


def parse_gammas(text: str, name: str = "gammas") -> np.ndarray:
    """A comma-separated list of rotations in degrees (``"-90,0,45.5"``) as a float32 array
    ``[G]``. Raises ``ConfigError`` naming the bad item for empty lists, empty items,
    non-numbers and non-finite values."""
    raw = str(text).strip()
    if not raw:
        raise ConfigError(f"{name} must be a comma-separated list of degrees, got {text!r}")
    values = []
    for item in raw.split(","):
        if not item.strip():
            raise ConfigError(f"{name} has an empty item in {text!r}")
        try:
            values.append(parse_gamma(item, name))
        except ConfigError:
            raise ConfigError(f"{name} must be finite numbers of degrees, got {item.strip()!r} in {text!r}") from None
    return np.asarray(values, dtype=np.float32)


def ensure_out_dir(path) -> Path:
    """Create the output folder ``path`` (with parents) and return it; ``ConfigError`` when it
    exists and is not a folder, or a parent is a file."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out must be a folder, but {str(out)!r} exists and is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ConfigError(f"--out cannot be created: a parent of {str(out)!r} is a file") from None
    return out


# ------------------------------------------------------------------------------------------
# CSV / JSON


def _cell(value) -> Any:
    """A CSV cell: numbers as plain Python numbers (floats with repr precision)."""
    if isinstance(value, (np.generic, np.ndarray)) or hasattr(value, "__array__"):
        arr = np.asarray(value)
        if arr.ndim == 0:
            value = arr.item()
    return value


def write_csv(path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write ``header`` then ``rows`` (each as long as ``header``) to ``path``; returns it."""
    path = Path(path)
    header = list(header)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for i, row in enumerate(rows):
            row = [_cell(v) for v in row]
            if len(row) != len(header):
                raise ValueError(f"CSV row {i} has {len(row)} cells, header has {len(header)}")
            writer.writerow(row)
    return path


def to_floats(array) -> list:
    """A (nested) list of Python floats from any array-like."""
    return np.asarray(array, dtype=np.float64).tolist()


def eval_result_to_json(result) -> dict:
    """``{"J": mean, "J_per_target": [8 floats]}`` from a ``jaxtp.evaluate.EvalResult``."""
    return {"J": float(np.asarray(result.J)), "J_per_target": to_floats(result.J_per_target)}


def sweep_means(sweep: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Mean J over targets ``([G], [G])`` (stationary, moving) from ``gamma_sweep``'s output."""
    return (
        np.asarray(sweep["stationary"], np.float64).mean(axis=-1),
        np.asarray(sweep["moving"], np.float64).mean(axis=-1),
    )


def sweep_to_json(gammas, sweep: Mapping[str, Any]) -> list[dict]:
    """``[{"gamma": g, "stationary": J, "moving": J}, ...]`` (mean J over targets)."""
    stat, mov = sweep_means(sweep)
    return [
        {"gamma": float(g), "stationary": float(s), "moving": float(m)}
        for g, s, m in zip(np.asarray(gammas, np.float64), stat, mov)
    ]


def write_sweep_csv(path, gammas, sweep: Mapping[str, Any]) -> Path:
    """``gamma_deg,J_stationary,J_moving`` (mean J over targets), one row per gamma."""
    stat, mov = sweep_means(sweep)
    rows = zip(np.asarray(gammas, np.float64).tolist(), stat.tolist(), mov.tolist())
    return write_csv(path, ["gamma_deg", "J_stationary", "J_moving"], rows)


def write_eval_csv(path, results: Mapping[str, Any], angles_deg=None) -> Path:
    """``condition,target,angle_deg,J`` for every target of every ``EvalResult`` in
    ``results`` (``{"stationary": ..., "moving": ...}``)."""
    rows = []
    for condition, result in results.items():
        per_target = np.asarray(result.J_per_target, np.float64)
        n = per_target.shape[-1]
        angles = np.arange(n) * (360.0 / n) if angles_deg is None else np.asarray(angles_deg, np.float64)
        for i in range(n):
            rows.append([condition, i, float(angles[i]), float(per_target[i])])
    return write_csv(path, ["condition", "target", "angle_deg", "J"], rows)


# ------------------------------------------------------------------------------------------
# Plots


def _new_figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def plot_gamma_sweep(
    path,
    gammas,
    curves: Mapping[str, tuple[Any, Any]],
    title: str = "Evaluation cost J against control rotation",
) -> Path:
    """J against gamma: ``curves`` maps a label (e.g. ``"LQR"``) to ``(J_stationary [G],
    J_moving [G])``; stationary solid, moving dashed, one colour per label. Writes a PNG."""
    gammas = np.asarray(gammas, np.float64)
    fig = _new_figure(7.0, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    for i, (label, (stat, mov)) in enumerate(curves.items()):
        colour = f"C{i % 10}"
        ax.plot(gammas, np.asarray(stat, np.float64), "-o", color=colour, ms=3, label=f"{label} stationary")
        ax.plot(gammas, np.asarray(mov, np.float64), "--s", color=colour, ms=3, label=f"{label} moving")
    ax.set_xlabel("rotation γ (degrees)")
    ax.set_ylabel("J (mean over 8 targets)")
    ax.set_title(title)
    if gammas.size and gammas.min() <= -180 and gammas.max() >= 180:
        ax.set_xticks(np.arange(-180, 181, 45))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(Path(path), dpi=120)
    return Path(path)


def plot_trajectories(path, results: Mapping[str, Any], title: str | None = None, limit: float = 1.0) -> Path:
    """One panel per ``EvalResult`` in ``results`` (label -> result): the true positions of
    every episode (solid), the target's path (dotted) and its final position (x). PNG."""
    n = max(len(results), 1)
    fig = _new_figure(4.2 * n, 4.4)
    for k, (label, result) in enumerate(results.items()):
        ax = fig.add_subplot(1, n, k + 1)
        pos = np.asarray(result.traj.pos, np.float64)  # [8, T+1, 2]
        target = np.asarray(result.traj.target, np.float64)[..., :2]
        per_target = np.asarray(result.J_per_target, np.float64)
        for i in range(pos.shape[0]):
            colour = f"C{i % 10}"
            ax.plot(target[i, :, 0], target[i, :, 1], ":", color=colour, lw=1)
            ax.plot(target[i, -1, 0], target[i, -1, 1], "x", color=colour, ms=6)
            ax.plot(pos[i, :, 0], pos[i, :, 1], "-", color=colour, lw=1.2)
        ax.plot(0.0, 0.0, "k.", ms=5)
        ax.set_xlim(-limit, limit)
        ax.set_ylim(-limit, limit)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{label}: J = {per_target.mean():.3f}", fontsize="medium")
        ax.set_xlabel("x1")
        if k == 0:
            ax.set_ylabel("x2")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(Path(path), dpi=120)
    return Path(path)
