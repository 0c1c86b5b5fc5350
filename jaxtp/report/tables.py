"""Output folders and CSV tables, shared by the report and the evaluation scripts.

No JAX here (the evaluation scripts check ``--out`` before importing it).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from jaxtp.validation import ConfigError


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
