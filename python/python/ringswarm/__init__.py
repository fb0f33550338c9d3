"""ringswarm: continuification control of a swarm on a ring, from Python.

Three calls, each returning NumPy arrays:

- :func:`run` runs one scenario on the in-process engine (the same library as
  ``ringswarm run --engine inprocess``, bit for bit), or as real agent processes with
  ``engine="processes"``;
- :func:`sweep` runs a grid over scenario keys x seeds and returns the per-(case, seed) table;
- :func:`load` reads any run directory (in-process, processes, several hosts) back.

A scenario is a dict (nested ``{"control": {"kp": 100}}`` or dotted ``{"control.kp": 100}``),
a TOML string, or a path to a scenario file; keyword overrides use the same dotted keys
(``**{"control.kp": 100}``, or ``control__kp=100``). Every key and its range is in the
README's "Scenario keys" table and in :data:`KEYS`. A bad key or value raises ``ValueError``
with the library's message, which names the key and the allowed range.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sysconfig
import tempfile
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple, Union

import numpy as np

from . import _ringswarm

__all__ = [
    "KEYS",
    "RunResult",
    "SweepTable",
    "find_binary",
    "load",
    "resolve",
    "run",
    "sweep",
]

__version__: str = _ringswarm.__version__

#: Every scenario key (dotted), as ``ringswarm run --set KEY=VALUE`` takes them.
KEYS: Tuple[str, ...] = tuple(_ringswarm.KEYS)

Scenario = Union[None, str, "os.PathLike[str]", Dict[str, Any]]

#: The series a :class:`RunResult` carries, in order.
_FIELDS = (
    "t",
    "tick",
    "kl",
    "l2",
    "w1",
    "min_gap",
    "mass_coord_error",
    "mass_coord_error_window",
    "agents_live",
    "positions",
    "positions_t",
    "grid_x",
    "rho",
    "rho_d",
    "summary",
    "out",
)


class RunResult:
    """One run: its monitor series, positions, final density and ``summary.json``.

    Attributes (NumPy arrays unless said otherwise; one entry per monitor sample, every 0.1
    time units and at the end):

    - ``t``, ``tick``: the sample's time and tick;
    - ``kl``, ``l2``, ``w1``: KL(rho || rho_d), L2 and W1 on the circle (README: Metrics);
    - ``min_gap``: the smallest gap between neighbours;
    - ``mass_coord_error``, ``mass_coord_error_window``: max |n_i - exact| at the sample and
      since the previous one; ``agents_live``: the live agents;
    - ``positions``: T x N, agent i's position (radians) in column i at each sample, NaN
      while it was not live; ``positions_t``: their times;
    - ``grid_x``: the M grid points; ``rho``, ``rho_d``: the final KDE of the agents and the
      target on them;
    - ``summary``: ``summary.json`` as a dict (``final_kl``, ``final_positions``, ...);
    - ``out``: the run directory (a ``str``) when the run was written or loaded, else None.

    ``result["kl"]`` works as ``result.kl``; ``keys()`` lists the fields.
    """

    __slots__ = _FIELDS

    def __init__(self, fields: Dict[str, Any], summary: Optional[Dict[str, Any]] = None) -> None:
        raw = dict(fields)
        text = raw.pop("summary_json")
        raw["summary"] = json.loads(text) if summary is None else summary
        for name in _FIELDS:
            setattr(self, name, raw[name])

    @property
    def final_kl(self) -> float:
        """The final KL (``summary["final_kl"]``; NaN when the run recorded none)."""
        v = self.summary.get("final_kl")
        return float("nan") if v is None else float(v)

    @property
    def final_positions(self) -> np.ndarray:
        """The live agents' final positions in id order (``summary["final_positions"]``)."""
        pairs = sorted(self.summary.get("final_positions") or [])
        return np.array([x for _, x in pairs], dtype=float)

    def keys(self) -> Tuple[str, ...]:
        return _FIELDS

    def __getitem__(self, name: str) -> Any:
        if name not in _FIELDS:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(_FIELDS)

    def to_dict(self) -> Dict[str, Any]:
        """The fields as a plain dict."""
        return {name: getattr(self, name) for name in _FIELDS}

    def __repr__(self) -> str:
        n = self.positions.shape[1] if self.positions.ndim == 2 else 0
        return (
            f"RunResult(scenario={self.summary.get('scenario')!r}, "
            f"engine={self.summary.get('engine')!r}, agents={n}, samples={len(self.t)}, "
            f"final_kl={self.final_kl:.6g})"
        )


class SweepTable(dict):
    """The per-(case, seed) table of a sweep: a dict of NumPy columns, one row per run.

    Columns, in ``runs.csv``'s order: ``case``, ``label``, ``seed``, each swept key (numbers,
    angles in radians, or strings where a value is not a number), ``final_kl``, ``final_l2``,
    ``final_w1``, ``settling_time``, ``peak_kl_after_disturbance`` (NaN where it does not
    apply) and ``wall_s``. Beside the columns:

    - ``cases``: the per-case statistics of ``summary.csv`` (for each metric ``_n``,
      ``_mean``, ``_sd`` and the seeded bootstrap 95 % interval ``_ci_lo``, ``_ci_hi``), a
      dict of columns, one row per case;
    - ``kl_t``, ``kl``: KL(t) of every run (rows as the table's) on the sample times ``kl_t``;
    - ``out``: the sweep directory; ``runs``, ``ran``, ``kept``, ``missing``: how many runs
      the sweep has, ran now, found finished from before, and are still missing;
    - ``arrow``: the table as a ``pyarrow.Table`` when pyarrow is importable, else None.
    """

    def __init__(self, native: Dict[str, Any]) -> None:
        super().__init__((name, _column(v)) for name, v in native["table"])
        self.cases: Dict[str, np.ndarray] = {name: _column(v) for name, v in native["cases"]}
        self.kl_t: np.ndarray = native["kl_t"]
        self.kl: np.ndarray = native["kl"]
        self.out: str = native["out"]
        self.runs: int = native["runs"]
        self.ran: int = native["ran"]
        self.kept: int = native["kept"]
        self.missing: int = native["missing"]
        self.arrow = self.to_arrow() if _has_pyarrow() else None

    def to_arrow(self) -> Any:
        """The table as a ``pyarrow.Table`` (needs pyarrow)."""
        import pyarrow as pa

        return pa.table({name: pa.array(col) for name, col in self.items()})

    def __repr__(self) -> str:
        return (
            f"SweepTable({self.runs} runs in {len(self.cases.get('case', []))} cases, "
            f"columns={list(self.keys())}, out={self.out!r})"
        )


def _column(v: Any) -> np.ndarray:
    return v if isinstance(v, np.ndarray) else np.asarray(v, dtype=str)


def _has_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def _overrides(overrides: Dict[str, Any]) -> List[Tuple[str, Any]]:
    """Keyword overrides as (dotted key, value): ``control__kp`` is ``control.kp``."""
    return [(k.replace("__", "."), v) for k, v in overrides.items()]


def resolve(scenario: Scenario = None, **overrides: Any) -> str:
    """The scenario that :func:`run` would run, resolved and checked, as TOML text.

    ``scenario`` and ``overrides`` as for :func:`run`; ``ringswarm run FILE`` reads the text
    back unchanged. Raises ``ValueError`` naming the key and its allowed range.
    """
    return _ringswarm.resolve(scenario, _overrides(overrides))


def run(
    scenario: Scenario = None,
    *,
    engine: str = "inprocess",
    out: Union[None, str, "os.PathLike[str]"] = None,
    progress: Optional[Callable[[float, float, float, int], Any]] = None,
    **overrides: Any,
) -> RunResult:
    """Runs one scenario and returns its :class:`RunResult`.

    Args:
        scenario: None (the defaults: N = 100, K_p = 10, Delta = pi, t_f = 6), a dict of
            scenario keys (nested tables or dotted keys), a TOML string (any ``str`` with a
            newline or a ``=``), or the path of a scenario file (``str`` or ``os.PathLike``;
            ``swarm.file`` is then relative to it).
        engine: ``"inprocess"`` (default): the deterministic in-process engine of the
            ``ringswarm`` library, in this process, with the interpreter released while it
            runs (other Python threads go on); its result equals
            ``ringswarm run --engine inprocess`` with the same keys to the last bit.
            ``"processes"``: N agent processes and a coordinator, started by the
            ``ringswarm`` binary (see :func:`find_binary`), read back with :func:`load`.
        out: a directory to write the CLI's outputs into (``summary.json``,
            ``timeseries.csv``, ``positions.csv``, ``provenance.json``, the plots); by
            default nothing is written (processes runs go to a temporary directory that is
            removed).
        progress: in-process only: called as ``progress(t, t_final, kl, agents_live)`` every
            0.1 time units; an exception it raises is re-raised when the run ends. (The
            engine has no way to stop half-way: Ctrl-C during an in-process run takes effect
            when the run ends.)
        **overrides: scenario keys applied after ``scenario``, in order, as
            ``ringswarm run --set``: dotted keys through a dict, ``run(**{"control.kp": 100})``,
            or with ``__`` for the dot, ``run(control__kp=100)``. Angles take radians or
            strings such as ``"0.4pi"``.

    Raises:
        ValueError: a bad key or value (the message names the key and the allowed range), or
            a scenario the engine cannot run (``runtime.sync = "free"`` or late joiners
            in-process, the paper-grid controller as processes).
        FileNotFoundError: a scenario file (or ``swarm.file``) that does not exist, or no
            ``ringswarm`` binary for ``engine="processes"``.
        RuntimeError: the run itself failed.
    """
    pairs = _overrides(overrides)
    if engine == "inprocess":
        fields = _ringswarm.run(
            scenario, pairs, None if out is None else os.fspath(out), progress
        )
        return RunResult(fields)
    if engine == "processes":
        if progress is not None:
            raise ValueError(
                "progress: called by the in-process engine only; a processes run reports "
                "through its run directory"
            )
        return _run_processes(scenario, pairs, out)
    raise ValueError(f"engine = {engine!r}: allowed 'inprocess', 'processes'")


def find_binary() -> str:
    """The ``ringswarm`` executable that ``run(engine="processes")`` starts.

    Looked for, in order: the environment variable ``RINGSWARM_BIN`` (the path of the
    executable); ``ringswarm`` in this interpreter's scripts directory (a virtual
    environment's ``bin/``, e.g. after ``cargo install --path launch --root <venv>``);
    ``ringswarm`` on ``PATH``. The launcher itself finds ``ringswarm-agent`` and
    ``ringswarm-coordinator`` next to it or in ``RINGSWARM_BIN_DIR`` (as ``cargo build
    --release`` leaves them in ``target/release/``).
    """
    env = os.environ.get("RINGSWARM_BIN")
    if env:
        if not (os.path.isfile(env) and os.access(env, os.X_OK)):
            raise FileNotFoundError(f"RINGSWARM_BIN = {env!r}: not an executable file")
        return env
    scripts = sysconfig.get_path("scripts")
    if scripts:
        beside = os.path.join(scripts, "ringswarm")
        if os.path.isfile(beside) and os.access(beside, os.X_OK):
            return beside
    found = shutil.which("ringswarm")
    if found:
        return found
    raise FileNotFoundError(
        "no `ringswarm` binary for engine='processes': set RINGSWARM_BIN to it "
        "(cargo build --release leaves it in target/release/ringswarm), or put it on PATH"
    )


def _run_processes(scenario: Scenario, pairs: List[Tuple[str, Any]], out: Any) -> RunResult:
    text = _ringswarm.resolve(scenario, pairs, "processes")
    binary = find_binary()
    tmp = tempfile.mkdtemp(prefix="ringswarm-")
    try:
        path = os.path.join(tmp, "scenario.toml")
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
        run_dir = os.path.join(tmp, "run") if out is None else os.fspath(out)
        done = subprocess.run(
            [binary, "run", path, "--out", run_dir, "--quiet"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
        )
        message = done.stderr.strip().splitlines()
        last = message[-1] if message else ""
        if last.startswith("error: "):
            last = last[len("error: ") :]
        if done.returncode == 2:
            raise ValueError(last or f"{binary} refused the scenario (exit 2)")
        if done.returncode != 0:
            raise RuntimeError(
                f"{binary} run failed (exit {done.returncode}): {last}"
                + ("" if out is None else f"; what was measured is in {run_dir}")
            )
        result = load(run_dir)
        if out is None:
            result.out = None
        return result
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def load(run_dir: Union[str, "os.PathLike[str]"]) -> RunResult:
    """Reads a run directory back into a :class:`RunResult`.

    Any engine's directory: ``ringswarm run`` in-process or as processes, several hosts, a
    run cut short (its ``summary.json`` says ``complete: false``), or ``run(out=...)``. It
    reads ``summary.json``, ``timeseries.csv`` and ``positions.csv`` (empty cells, agents
    that were not live, are NaN); ``rho`` and ``rho_d`` are rebuilt from the final positions
    and the run's scenario as the coordinator computes them. Numbers are read back to the
    last bit (the files hold every f64 at full precision).
    """
    path = os.fspath(run_dir)
    try:
        with open(os.path.join(path, "summary.json"), encoding="utf-8") as f:
            summary = json.load(f)
    except FileNotFoundError as e:
        raise FileNotFoundError(f"{path}: no summary.json, not a run directory") from e
    except json.JSONDecodeError as e:
        raise ValueError(f"{os.path.join(path, 'summary.json')}: not JSON: {e}") from e
    finals = [(int(i), float(x)) for i, x in summary.get("final_positions") or []]
    return RunResult(_ringswarm.load(path, finals), summary)


def sweep(
    spec: Union[str, "os.PathLike[str]", Dict[str, Any]],
    out: Union[None, str, "os.PathLike[str]"] = None,
    jobs: Optional[int] = None,
    *,
    force: bool = False,
    progress: Optional[Callable[[int, int], Any]] = None,
) -> SweepTable:
    """Runs a sweep in-process (``ringswarm sweep``) and returns its :class:`SweepTable`.

    Args:
        spec: the sweep file's content as a dict (``{"name": ..., "seeds": 20, "set": {...},
            "grid": {"control.kp": [10, 100]}}``), as TOML text, or its path (a relative
            ``scenario`` in it is taken from the file's directory; from the working directory
            for a dict or text).
        out: the sweep directory, default ``runs/sweep-<name>`` as the CLI's. Every run is
            written there as it finishes with ``runs.csv``, ``summary.csv`` and the plots; a
            second call into the same directory runs only what is missing.
        jobs: runs at once, 1..=256 (default: the cores).
        force: run every case again, finished or not.
        progress: called as ``progress(done, total)`` after each run (from worker threads).

    Raises ``ValueError`` for a bad sweep key or scenario value (naming it and the case),
    before anything runs.
    """
    native = _ringswarm.run_sweep(
        spec, None if out is None else os.fspath(out), jobs, force, progress
    )
    return SweepTable(native)
