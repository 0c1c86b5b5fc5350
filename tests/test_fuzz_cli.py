"""Fuzzing every script's command line (hypothesis), from the script's own argparse parser.

Every ``scripts/*.py`` is found and asked for its parser (``build_parser()``); flag sets are
drawn from the parser's options: values in and out of range, huge, tiny, negative, non-finite,
wrong types, empty strings, odd paths (spaces, unicode, a file, overlong names), repeated
flags, on the ``tiny`` preset. Each case runs as a subprocess in a fresh folder, under a memory
cap (``RLIMIT_AS``) and a deadline. The outcome must be one of

- exit 0, and with ``--json`` exactly one valid, finite JSON object on stdout;
- exit 2 with exactly one line on stderr (nothing on stdout);
- (training scripts) exit 3, the documented stop after non-finite updates, its last line ``stopped: ...``;

never a traceback, a hang past the deadline, or a file created, changed or removed outside
``--out``.

Two profiles. ``invalid`` (in ``make test``): every case holds at least one value no script may
accept, placed last; it must exit 2 with one line and leave the folder untouched (nothing is
written before the input is accepted), and is cheap because the scripts check their input
before importing JAX. ``mixed`` (``make fuzz``; valid runs included, so minutes per case):
any flags, the outcome rule above. ``JAXTP_FUZZ_EXAMPLES`` sets the examples per script and
profile; ``JAXTP_FUZZ_PROFILES`` the profiles (``invalid,mixed``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import load_script
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "scripts").glob("*.py") if not p.name.startswith("_"))
PROFILES = os.environ.get("JAXTP_FUZZ_PROFILES", "invalid").split(",")
EXAMPLES = int(os.environ.get("JAXTP_FUZZ_EXAMPLES", "12"))
LOG = os.environ.get("JAXTP_FUZZ_LOG")  # append each case (script, argv, exit status) as a JSON line
DEADLINE_S = float(os.environ.get("JAXTP_FUZZ_DEADLINE_S", "600"))
MEMORY_CAP = 6 * 2**30
TIME_LIMIT_S = "60"  # $JAXTP_TIME_LIMIT_S: valid training runs estimated longer are refused
DOCUMENTED_STOPS = {"train.py": (3,), "reproduce.py": (3,)}
NEVER = ("--help", "-h", "--debug")  # documented to print help / a traceback
PATH_DESTS = {"out", "run", "from_dir"}

# Values no option may accept, whatever it means (the "invalid" profile places one last).
BAD_INT = ["abc", "", "1.5", "1e3", "99999999999999999999999", "--", "0x10"]
BAD_FLOAT = ["nan", "inf", "-inf", "1e309", "1e308", "-3.5e38", "abc", "", "1,5"]
BAD_TEXT = ["", "nan", "inf,0", "1e309", ",,", "\n"]
BAD_PATH = ["", "/dev/null", "a_file", "a_file/below", "x" * 300]
BAD = {"int": BAD_INT, "float": BAD_FLOAT, "text": BAD_TEXT, "path": BAD_PATH}
# The "mixed" profile draws good values mostly, edge values (valid for some options, out of
# range for others: huge, tiny, zero, negative) often, bad ones and free unicode text at times.
GOOD = {
    "int": ["1", "2", "3"],
    "float": ["0.5", "1", "0.001", "30", "-90"],
    "text": ["0", "45", "-90,0,90", "0.5,0,0,0.5", "1,0,0,1", "iterations=1", "transition_hidden=8", "tiny"],
    "path": ["out", "out dir", "ünï cödé/ø", "deep/a/b/c", "./out2", "../sibling"],
}
EDGE = {
    "int": ["0", "-1", "7", "2147483647", "2147483648", "4294967296", "10000000000"],
    "float": ["0", "-0", "1e-45", "1e-320", "1e38", "3.5e38", "361", "1e300"],
    "text": ["nope=1", "iterations=-1", "rotation_deg=1e308", "0," * 1500 + "0", "quick", "1e38", "-0"],
    "path": [" ", "a_file/../out3", "/proc/no/such/dir"],
}
WEIGHTS = {"good": 5, "edge": 2, "bad": 1, "free": 1}


def parser_of(script: Path) -> argparse.ArgumentParser:
    return load_script(script).build_parser()


def options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in parser._actions
        if a.option_strings and not set(a.option_strings) & set(NEVER) and not isinstance(a, argparse._HelpAction)
    ]


def _kind(action: argparse.Action) -> str:
    if action.nargs == 0:
        return "flag"
    if action.dest in PATH_DESTS or str(action.metavar or "").upper() in ("DIR", "PATH", "FILE"):
        return "path"
    if action.type is int:
        return "int"
    if action.type is float:
        return "float"
    return "text"


def _pools(action: argparse.Action, run_fixture: str) -> dict[str, list[str]]:
    """``{"good", "edge", "bad"}`` value pools for one option (empty for a flag)."""
    kind = _kind(action)
    if kind == "flag":
        return {"good": [], "edge": [], "bad": []}
    pools = {"good": GOOD[kind], "edge": EDGE[kind], "bad": BAD[kind]}
    if action.choices is not None:
        pools = {"good": [str(c) for c in action.choices], "edge": ["TINY"], "bad": ["", "sideways"]}
    if action.dest == "run":
        pools["good"] = [run_fixture]
    return pools


def _fragment(option: str, value: str, flag: bool, form: int) -> list[str]:
    if flag:
        return [option]
    return [f"{option}={value}"] if form else [option, value]


@st.composite
def command_lines(draw, parser: argparse.ArgumentParser, run_fixture: str, bad_last: bool) -> list[str]:
    """Flags drawn from ``parser``: 0 to 4 of any kind (repeats allowed), then, with
    ``bad_last``, one option with a value no option may accept (not repeated after it)."""
    acts = options(parser)
    weighted = [k for k, w in WEIGHTS.items() for _ in range(w)]
    out: list[str] = []
    for _ in range(draw(st.integers(0, 4))):
        action = draw(st.sampled_from(acts))
        pools, which = _pools(action, run_fixture), draw(st.sampled_from(weighted))
        if which == "free" or not pools[which]:
            value = draw(st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12))
        else:
            value = draw(st.sampled_from(pools[which]))
        option, form = draw(st.sampled_from(action.option_strings)), draw(st.integers(0, 1))
        out += _fragment(option, value, action.nargs == 0, form)
    if bad_last:
        action = draw(st.sampled_from([a for a in acts if _pools(a, run_fixture)["bad"]]))
        value = draw(st.sampled_from(_pools(action, run_fixture)["bad"]))
        out += _fragment(draw(st.sampled_from(action.option_strings)), value, False, draw(st.integers(0, 1)))
    return out


def base_args(parser: argparse.ArgumentParser, run_fixture: str) -> list[str]:
    """A cheap valid start on the tiny preset, built from what the parser offers."""
    have = {s for a in parser._actions for s in a.option_strings}
    out: list[str] = []
    for option, value in (
        ("--preset", "tiny"),
        ("--run", run_fixture),
        ("--out", "out"),
        ("--iterations", "1"),
        ("--open-loop-steps", "2"),
        ("--gamma-step", "60"),
        ("--override", "iterations=2"),
    ):
        if option in have:
            out += [option, value]
    if "--no-progress" in have:
        out.append("--no-progress")
    return out


def snapshot(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` (links not followed) with its kind, size and mtime."""
    seen = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st_ = p.lstat()
            seen[str(p.relative_to(root))] = (st_.st_mode, st_.st_size, st_.st_mtime_ns)
    return seen


def effective_out(parser: argparse.ArgumentParser, argv: list[str], cwd: Path) -> Path | None:
    """Where the script may write: its ``--out`` as its parser reads ``argv`` (None: nowhere)."""
    try:
        ns, _ = parser.parse_known_args(argv)
    except SystemExit:
        return None
    out = getattr(ns, "out", None)
    return None if out in (None, "") else (cwd / str(out)).resolve()


def _within_out(path: Path, out: Path | None) -> bool:
    """``path`` is ``out``, inside it, or one of the folders created to hold it."""
    if out is None:
        return False
    path = path.resolve()
    return path == out or path.is_relative_to(out) or out.is_relative_to(path)


# The memory cap is set by a small launcher that then execs the script (a preexec_fn would fork
# this multithreaded JAX process).
LAUNCH = (
    "import os, resource, sys; c = int(sys.argv[1]); resource.setrlimit(resource.RLIMIT_AS, (c, c)); "
    "os.execv(sys.executable, [sys.executable, *sys.argv[2:]])"
)


def run_case(script: Path, argv: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(
        [sys.executable, "-c", LAUNCH, str(MEMORY_CAP), str(script), *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=DEADLINE_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"{script.name} {argv!r} hung past the {DEADLINE_S:.0f} s deadline")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _strict_json(text: str):
    def refuse(name):
        raise ValueError(f"non-finite JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def _finite(x) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    return not isinstance(x, float) or math.isfinite(x)


def check_outcome(script: Path, argv: list[str], res: subprocess.CompletedProcess, wants_json: bool, strict: bool):
    case = f"{script.name} {argv!r}: exit {res.returncode}\nstdout: {res.stdout[-2000:]}\nstderr: {res.stderr[-3000:]}"
    assert "Traceback (most recent call last)" not in res.stderr, case
    if strict:
        assert res.returncode == 2, "a value no option may accept was not refused: " + case
    if res.returncode == 2:
        lines = res.stderr.splitlines()
        assert len(lines) == 1 and lines[0].strip(), "exit 2 must give exactly one line: " + case
        assert res.stdout == "", case
    elif res.returncode == 0:
        if wants_json:
            lines = res.stdout.splitlines()
            assert len(lines) == 1, "--json must print exactly one JSON object: " + case
            payload = _strict_json(lines[0])
            assert isinstance(payload, dict) and _finite(payload), case
    else:
        assert res.returncode in DOCUMENTED_STOPS.get(script.name, ()), case
        assert res.stderr.strip().splitlines()[-1].startswith("stopped: "), case


@pytest.fixture(scope="module")
def run_fixture(tmp_path_factory) -> Path:
    """A tiny run as training leaves it after its start: config.json and the iteration-0
    checkpoint (no training: the fuzzed evaluation scripts only read it)."""
    from jaxtp.config import preset
    from jaxtp.run import checkpoint as ckpt
    from jaxtp.run.files import save_config
    from jaxtp.train import initial_state

    run = tmp_path_factory.mktemp("fuzz_run") / "run"
    run.mkdir()
    cfg = preset("tiny")
    save_config(run, cfg, 1, "tiny")
    ckpt.save(run / "checkpoints", 0, initial_state(cfg, 0), [], info={"config": cfg.to_dict(), "seeds": 1})
    return run


@pytest.fixture(scope="module")
def fuzz_env(tmp_path_factory) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAXTP_")}
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(tmp_path_factory.mktemp("fuzz_jax_cache")))
    env.update(MPLCONFIGDIR=str(tmp_path_factory.mktemp("fuzz_mpl")), JAXTP_TIME_LIMIT_S=TIME_LIMIT_S)
    return env


def test_every_script_exposes_its_parser():
    """The fuzz test reads each script's flags from ``build_parser()``; a new script gets fuzzed
    as soon as it exists, so it must offer one."""
    assert len(SCRIPTS) >= 4
    for script in SCRIPTS:
        assert isinstance(parser_of(script), argparse.ArgumentParser), script.name


def _fuzz(script: Path, profile: str, run_fixture: Path, fuzz_env: dict, tmp_path_factory) -> None:
    parser = parser_of(script)
    base = base_args(parser, str(run_fixture))

    @settings(
        max_examples=EXAMPLES,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(extra=command_lines(parser, str(run_fixture), bad_last=profile == "invalid"))
    def case(extra):
        root = tmp_path_factory.mktemp(f"fuzz_{script.stem}").resolve()
        cwd = root / "cwd"
        cwd.mkdir()
        (cwd / "a_file").write_text("a file, not a folder\n")
        argv = base + extra
        before, run_before = snapshot(root), snapshot(run_fixture)
        res = run_case(script, argv, cwd, fuzz_env)
        try:
            ns, _ = parser.parse_known_args(argv)
            wants_json = bool(getattr(ns, "json", False))
        except SystemExit:
            wants_json = False
        if LOG:
            with open(LOG, "a") as f:
                f.write(
                    json.dumps(
                        {
                            "script": script.name,
                            "profile": profile,
                            "argv": argv,
                            "rc": res.returncode,
                            "err": res.stderr.strip().splitlines()[-1:],
                        }
                    )
                    + "\n"
                )
        check_outcome(script, argv, res, wants_json, strict=profile == "invalid")
        after = snapshot(root)
        changed = {p for p in set(before) | set(after) if before.get(p) != after.get(p)} - {"cwd"}
        out = effective_out(parser, argv, cwd) if profile != "invalid" else None  # invalid: nothing written
        outside = {p for p in changed if not _within_out(root / p, out)}
        assert not outside, f"{script.name} {argv!r} touched {sorted(outside)[:5]} outside --out {out}"
        assert snapshot(run_fixture) == run_before, f"{script.name} {argv!r} changed the run it read"

    case()


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_fuzz_command_line(script, profile, run_fixture, fuzz_env, tmp_path_factory):
    _fuzz(script, profile, run_fixture, fuzz_env, tmp_path_factory)
