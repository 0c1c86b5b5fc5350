"""Mean and spread over seeds of the claims' numbers, and the verdict a spread allows.

A number measured on ``S`` seeds is a ``Spread``: its per-seed values ``[S]``, their mean, min and
max. A seed-independent number (the LQR's, the optimum's, the LQR's overshoot) is a ``Spread`` of
one value, which counts for every seed.

A claim's criterion is a list of ``Check``s, each comparing one ``Spread`` with a threshold. A seed
meets the criterion when its values meet every check; the mean meets it when every check holds
for the ``Spread``s' means. ``decide`` gives

- ``"holds"``: the mean and every seed meet the criterion (no spread crosses a threshold);
- ``"does not hold"``: neither the mean nor any seed meets it (for a criterion of one check: the
  whole spread lies on the failing side);
- ``"mixed"``: otherwise, with a sentence naming the seeds on each side.

A comparison between the two training regimes is made per seed pair (seed ``i`` of the
stationary run against seed ``i`` of the moving one), so its spread is that of the pairs.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import chex
import numpy as np

HOLDS, MIXED, FAILS = "holds", "mixed", "does not hold"
VERDICTS = (HOLDS, MIXED, FAILS)

OPS: dict[str, Callable] = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal, ">": np.greater}
NEGATED = {"<=": ">", "<": ">=", ">=": "<", ">": "<="}


@dataclasses.dataclass(frozen=True)
class Spread:
    """One number over seeds: ``per_seed [S]`` (float64; ``S = 1`` for a seed-independent one)."""

    per_seed: np.ndarray

    @property
    def mean(self) -> float:
        return float(np.mean(self.per_seed))

    @property
    def lo(self) -> float:
        return float(np.min(self.per_seed))

    @property
    def hi(self) -> float:
        return float(np.max(self.per_seed))

    def to_json(self) -> dict:
        """``{"mean", "min", "max", "per_seed": [S]}``."""
        return {"mean": self.mean, "min": self.lo, "max": self.hi, "per_seed": self.per_seed.tolist()}

    def text(self, fmt: Callable[[float], str] = lambda x: f"{x:.3g}") -> str:
        """``"mean [min–max]"``, or just the value when there is one."""
        if self.per_seed.size == 1:
            return fmt(self.mean)
        return f"{fmt(self.mean)} [{fmt(self.lo)}–{fmt(self.hi)}]"


def spread(values) -> Spread:
    """A ``Spread`` of ``values``: a scalar (seed-independent) or ``[S]`` per seed."""
    per_seed = np.atleast_1d(np.asarray(values, np.float64))
    chex.assert_rank(per_seed, 1)
    if per_seed.size == 0:
        raise ValueError("a spread needs at least one value")
    return Spread(per_seed)


@dataclasses.dataclass(frozen=True)
class Check:
    """``value op threshold`` (``op`` in ``OPS``), ``name`` as in the claim's measured numbers."""

    name: str
    value: Spread
    op: str
    threshold: float

    def met(self, x) -> np.ndarray:
        return np.asarray(OPS[self.op](x, self.threshold))

    def per_seed(self, n_seeds: int) -> np.ndarray:
        """``[n_seeds]`` bool: whether each seed meets the check (a single value counts for all)."""
        v = self.value.per_seed
        if v.size not in (1, n_seeds):
            raise ValueError(f"{self.name}: {v.size} values for {n_seeds} seeds")
        return np.broadcast_to(self.met(v), (n_seeds,))


def _seed_list(labels: Sequence) -> str:
    words = [str(s) for s in labels]
    text = words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]
    return ("seed " if len(words) == 1 else "seeds ") + text


@dataclasses.dataclass(frozen=True)
class Verdict:
    verdict: str  # one of VERDICTS
    reason: str  # "" unless MIXED: the seeds on each side of the threshold and the mean's side
    mean_met: bool  # the means meet every check
    seeds_met: np.ndarray  # [S] bool: each seed meets every check


def decide(checks: Sequence[Check], seeds: Sequence[int]) -> Verdict:
    """The verdict of a criterion (every check) over ``seeds`` (the seeds' labels, ``[S]``).

    For ``MIXED`` the reason names the seeds that meet the criterion, those that do not (each
    with the first check it misses) and how the mean fares."""
    n = len(seeds)
    if n == 0 or not checks:
        raise ValueError("a verdict needs seeds and at least one check")
    met = np.stack([c.per_seed(n) for c in checks])  # [C, S]
    per_seed = np.asarray(met.all(axis=0), bool)  # [S]
    mean_ok = all(bool(c.met(c.value.mean)) for c in checks)
    if mean_ok and per_seed.all():
        return Verdict(HOLDS, "", mean_ok, per_seed)
    if not mean_ok and not per_seed.any():
        return Verdict(FAILS, "", mean_ok, per_seed)
    good = [s for s, ok in zip(seeds, per_seed) if ok]
    bad, why = [], []
    for i, s in enumerate(seeds):
        if not per_seed[i]:
            c = checks[int(np.argmin(met[:, i]))]  # the first check seed i misses
            v = c.value.per_seed[i if c.value.per_seed.size > 1 else 0]
            bad.append(s)
            why.append(f"seed {s}: {c.name} = {v:.3g}, {NEGATED[c.op]} {c.threshold:g}")
    head = f"{_seed_list(good)} {'meets' if len(good) == 1 else 'meet'} the criterion, " if good else ""
    reason = (
        f"Mixed over the seeds: {head}{_seed_list(bad)} {'does' if len(bad) == 1 else 'do'} not "
        f"({'; '.join(why)}); the mean {'meets' if mean_ok else 'misses'} it, so the spread crosses the threshold."
    )
    return Verdict(MIXED, reason, mean_ok, per_seed)


def record(cid, claim, paper, measured: dict[str, Spread], checks, criterion, texts: dict, seeds) -> dict:
    """A claim's dict: ``checks`` decided over ``seeds``; ``texts``: ``{HOLDS: str, FAILS: str}``,
    the comment when the mean and every seed agree (a mixed verdict explains the split, then
    gives the text of the mean's side)."""
    v = decide(checks, seeds)
    if v.verdict == MIXED:
        mean_text = texts[HOLDS if v.mean_met else FAILS]
        keep = mean_text[1:2] in (" ", "_") or mean_text[:2].isupper()  # "J 0.38 ...", "AR ..." stay
        comment = f"{v.reason} On the mean: {mean_text if keep else mean_text[:1].lower() + mean_text[1:]}"
    else:
        comment = texts[v.verdict]
    return {
        "id": cid,
        "claim": claim,
        "paper": paper,
        "measured": {k: m.to_json() for k, m in measured.items()},
        "verdict": v.verdict,
        "holds": v.verdict == HOLDS,
        "criterion": criterion,
        "comment": comment,
        "seeds": [int(s) for s in seeds],
    }
