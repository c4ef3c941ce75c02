"""Monte Carlo sweeps: many full lockstep runs of the daemon against the emulator, in parallel.

Each run is `harness.run_on_emulator` on a scenario with the sweep's parameters set: the real
daemon and the real emulator exchanging frames, not a shortcut loop. A run that raises, ends in
FAULT, diverges (no finite metrics) or breaks a bound of the spec is a failed row with its
reason, never a lost one. Runs are independent tasks keyed by (draw, controller), so the table
is the same whether they ran in one process, a local pool or on a Dask cluster.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import itertools
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from afsmc_hil.config.daemon import parse_config
from afsmc_hil.config.scenario import parse_scenario, read_scenario_table
from afsmc_hil.daemon.loop import DaemonState
from afsmc_hil.emulation.harness import run_on_emulator
from afsmc_hil.errors import AfsmcHilError, ConfigError, ScenarioError
from afsmc_hil.sweep.spec import (
    METRIC_KEYS,
    SweepSpec,
    SweepSpecError,
    scenario_number,
    set_dotted,
)


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: everything a worker needs, picklable. The base scenario is its
    document as the sweep read it when it started: a worker need not see the file (a Dask
    worker on another machine, or in another folder), and an edit during the sweep is not
    half of it."""

    draw: int
    controller: str
    params: tuple[tuple[str, float], ...]
    base_scenario: str
    duration_s: float
    bounds: tuple[tuple[str, float], ...]
    base_doc: Mapping[str, Any]
    base_source: str


def tasks(spec: SweepSpec) -> Iterator[RunTask]:
    """Every run of the sweep, in a fixed order; `relative` values already resolved, and the
    scenario's `seed` (noise, random faults) drawn for each draw unless the spec varies it.
    The spec is checked against its scenario here; the runs are made as they are taken, so
    a sweep of millions starts at once and holds only the runs in flight."""
    base_doc, base_source, name = read_base_scenario(spec)
    base = parse_scenario(base_doc, source=base_source, name=name)
    # a key the scenario does not have, or an integer key given fractions, would fail every
    # run: one error before any
    base_values: dict[str, float] = {}
    integers: set[str] = set()
    for i, v in enumerate(spec.vary):
        value = scenario_number(base, v.key, where=f"{spec.source}: key 'vary[{i}].key'")
        if isinstance(value, int):
            if v.distribution not in ("choice", "grid") or v.relative:
                raise SweepSpecError(
                    f"{spec.source}: key 'vary[{i}]': {v.key} is an integer; vary it by choice "
                    "or grid, without relative"
                )
            fractions = [x for x in v.values if not x.is_integer()]
            if fractions:
                raise SweepSpecError(
                    f"{spec.source}: key 'vary[{i}].values': {v.key} is an integer, "
                    f"got {fractions[0]:g}"
                )
            integers.add(v.key)
        base_values[v.key] = float(value)
    relative = {v.key for v in spec.vary if v.relative}
    return _runs(spec, base_values, integers, relative, base_doc, base_source)


def read_base_scenario(spec: SweepSpec) -> tuple[dict[str, Any], str, str]:
    """The base scenario's document, source and name; a `SweepSpecError` naming the spec and
    its `base_scenario` key when there is no such scenario or its file cannot be read."""
    try:
        return read_scenario_table(spec.base_scenario)
    except ScenarioError as exc:
        raise SweepSpecError(f"{spec.source}: key 'base_scenario': {exc}") from None


def _runs(
    spec: SweepSpec,
    base_values: dict[str, float],
    integers: set[str],
    relative: set[str],
    base_doc: Mapping[str, Any],
    base_source: str,
) -> Iterator[RunTask]:
    for draw, values in spec.parameter_sets():
        resolved = tuple(
            (k, int(x) if k in integers else base_values[k] * x if k in relative else x)
            for k, x in values.items()
        )
        if "seed" not in values:
            # the noise and the random faults of a draw are its own, as its parameters are
            run_seed = np.random.default_rng([spec.seed, draw, 1]).integers(2**31)
            resolved += (("seed", int(run_seed)),)
        for controller in spec.controllers:
            yield RunTask(
                draw,
                controller,
                resolved,
                spec.base_scenario,
                spec.duration_s,
                tuple(spec.bounds.items()),
                base_doc,
                base_source,
            )


def run_task(task: RunTask) -> dict[str, Any]:
    """One row of the table. Never raises: every failure is a row with its reason."""
    row: dict[str, Any] = {"draw": task.draw, "controller": task.controller}
    row.update(dict(task.params))
    start = time.perf_counter()
    try:
        source = task.base_source
        doc: dict[str, Any] = copy.deepcopy(dict(task.base_doc))
        for key, value in task.params:
            set_dotted(doc, key, value, source="sweep")
        doc.setdefault("controller", {})["type"] = task.controller
        loop: dict[str, Any] = {"duration_s": task.duration_s} if task.duration_s else {}
        config = parse_config(
            {**doc, "bus": {"interface": "virtual"}, "loop": loop, "log": {"enabled": False}},
            source=f"{source} (sweep draw {task.draw})",
        )
        run = run_on_emulator(config, link="pipe")
        metrics = run.metrics.as_dict() if run.metrics is not None else {}
        row.update({k: metrics.get(k) for k in METRIC_KEYS})
        reason = ""
        if run.result.exit_code != 0:
            reason = f"{run.result.state.value}: {run.result.message}"
        elif run.metrics is None:
            reason = "too short: fewer than 2 control cycles, no figures of merit"
        elif not _finite(metrics.get("rmse_m")):
            reason = "diverged: no finite tracking error"
        else:
            broken = [
                f"{k} {_show(metrics.get(k))} > {bound:g}"
                if metrics.get(k) is not None
                else f"{k} {_missing(k)}, bound {bound:g}"
                for k, bound in task.bounds
                if not (_finite(metrics.get(k)) and float(metrics[k] or 0.0) <= bound)
            ]
            reason = "; ".join(broken)
        row["failed"] = bool(reason)
        row["reason"] = reason
    except Exception as exc:  # a bug in one run must not lose the sweep
        row.update(dict.fromkeys(METRIC_KEYS))
        row["failed"] = True
        row["reason"] = f"error: {type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - start
    return row


def _finite(value: object) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)


def _show(value: object) -> str:
    return "none" if value is None else f"{value:g}"


def _missing(metric: str) -> str:
    """Why a run that tracked has no value of `metric`."""
    if metric == "settle_time_s":
        return "never settled"
    if metric.startswith("steady_"):
        return "not measured: the run ends before metrics.steady_start_s"
    return "not measured"


class Executor(Protocol):
    def map_unordered(self, tasks: Iterable[RunTask]) -> Generator[dict[str, Any], None, None]:
        """The rows of `tasks` as they finish; closing the generator cancels the rest."""
        ...


class SerialExecutor:
    """Every run in this process, one after the other."""

    def map_unordered(self, tasks: Iterable[RunTask]) -> Generator[dict[str, Any], None, None]:
        for task in tasks:
            yield run_task(task)


def _worker_signals() -> None:
    # A forked worker inherits the sweep command's SIGTERM handler; it ends on SIGTERM instead.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    # Ctrl-C goes to the terminal's whole process group: the sweep's own process stops the
    # pool, and a worker ends after its run. Left to a worker, it was a KeyboardInterrupt
    # traceback from each one that was waiting for a run.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class PoolExecutor:
    """A local process pool, one worker per core by default."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1

    def map_unordered(self, tasks: Iterable[RunTask]) -> Generator[dict[str, Any], None, None]:
        pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_worker_signals)
        todo = iter(tasks)
        in_flight: set[Future[dict[str, Any]]] = set()
        try:
            while True:
                for task in itertools.islice(
                    todo, IN_FLIGHT_PER_WORKER * self.workers - len(in_flight)
                ):
                    in_flight.add(pool.submit(run_task, task))
                if not in_flight:
                    return
                done, in_flight = wait(in_flight, return_when=FIRST_COMPLETED)
                broken = [f for f in done if f.exception() is not None]
                if broken:
                    # a worker that dies fails every run in flight at once: the runs that
                    # finished before it are rows all the same
                    for future in [*done, *in_flight]:
                        if future.done() and not future.cancelled() and future.exception() is None:
                            yield future.result()
                    broken[0].result()
                for future in done:
                    yield future.result()
        finally:
            # on an interrupt, the runs not started are dropped and the workers end after
            # the one they are in, so none outlives the sweep
            pool.shutdown(wait=True, cancel_futures=True)


IN_FLIGHT_PER_WORKER = 4
"""Runs handed to a local pool ahead of the results, per worker."""

DASK_IN_FLIGHT = 4096
"""Runs handed to a Dask scheduler ahead of the results: enough for a large cluster."""

CONNECT_TIMEOUT_S = 30
"""How long a Dask sweep waits for its scheduler to answer."""


def _check_dask_address(address: str) -> None:
    """ValueError for an address no Dask scheduler can have (no port, an unknown scheme),
    before a Client is made of it: a Client that fails on its address is left half started,
    the default client of the process, and its garbage collection can deadlock the next one."""
    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend

    scheme, location = parse_address(address, strict=False)
    backend = get_backend(scheme)
    with contextlib.suppress(NotImplementedError):  # inproc, ucx: no host and port to check
        backend.get_address_host_port(location)  # type: ignore[no-untyped-call]


class DaskExecutor:
    """Runs on an existing Dask distributed scheduler (`distributed.Client(address)`)."""

    def __init__(self, address: str) -> None:
        if not address.strip():
            # an unset variable (--dask "$SCHEDULER"): not a local pool in its place
            raise ConfigError("--dask: expected a scheduler address (tcp://HOST:PORT), got ''")
        try:
            from distributed import Client  # only a Dask sweep needs it
        except ImportError:
            raise AfsmcHilError(
                "--dask needs the distributed package, which is not installed here: "
                "pip install 'afsmc-hil[dask]'"
            ) from None
        try:
            _check_dask_address(address)
            self.client = Client(address, timeout=CONNECT_TIMEOUT_S)  # type: ignore[no-untyped-call]
        except ValueError as exc:  # no port, an unknown scheme, a malformed host
            raise ConfigError(
                f"--dask {address}: not a scheduler address (tcp://HOST:PORT): {exc}"
            ) from None
        except (OSError, TimeoutError) as exc:
            raise AfsmcHilError(
                f"--dask {address}: no Dask scheduler answers there ({exc})"
            ) from exc

    def map_unordered(self, tasks: Iterable[RunTask]) -> Generator[dict[str, Any], None, None]:
        from distributed import as_completed as dask_as_completed

        todo = iter(tasks)
        first = [self._submit(t) for t in itertools.islice(todo, DASK_IN_FLIGHT)]
        in_flight = dask_as_completed(first)  # type: ignore[no-untyped-call]
        try:
            for future in in_flight:
                yield future.result()
                for task in itertools.islice(todo, 1):
                    in_flight.add(self._submit(task))  # type: ignore[no-untyped-call]
        finally:
            self.client.cancel(list(in_flight.futures))  # type: ignore[no-untyped-call]

    def _submit(self, task: RunTask) -> Any:
        return self.client.submit(run_task, task, pure=False)

    def close(self) -> None:
        self.client.close()  # type: ignore[no-untyped-call]


class Progress:
    """Runs done, failures and ETA on one stderr line, when stderr is a terminal."""

    def __init__(self, total: int, *, enabled: bool | None = None) -> None:
        self.total = total
        self.done = 0
        self.failed = 0
        self.start = time.monotonic()
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def end(self) -> None:
        """Ends the line of a sweep that stopped before its last run."""
        if self.enabled and 0 < self.done < self.total:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.failed += bool(row.get("failed"))
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        width = 30
        filled = int(width * self.done / self.total)
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs, "
            f"{self.failed} failed, ETA {eta:4.0f} s"
        )
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run_sweep(
    spec: SweepSpec,
    executor: Executor,
    *,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Every row of the sweep, sorted by (draw, controller order). A KeyboardInterrupt
    (Ctrl-C) while it runs is a `SweepInterrupted` with the rows of the runs that finished."""
    todo = tasks(spec)
    total = spec.total_runs
    rows: list[dict[str, Any]] = []
    order = {name: i for i, name in enumerate(spec.controllers)}
    results = executor.map_unordered(todo)
    try:
        for row in results:
            rows.append(row)
            if progress is not None:
                progress(row)
    except KeyboardInterrupt:
        results.close()
        rows.sort(key=lambda r: (r["draw"], order[r["controller"]]))
        raise SweepInterrupted(rows, total) from None
    except Exception as exc:  # the executor itself: a worker killed (out of memory), a cluster gone
        results.close()
        rows.sort(key=lambda r: (r["draw"], order[r["controller"]]))
        raise SweepBroken(rows, total, f"{type(exc).__name__}: {str(exc).rstrip('.')}") from exc
    rows.sort(key=lambda r: (r["draw"], order[r["controller"]]))
    return rows


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by Ctrl-C (or SIGTERM turned into one) before its last run."""

    def __init__(self, rows: list[dict[str, Any]], total: int) -> None:
        super().__init__(f"interrupted after {len(rows)} of {total} runs")
        self.rows = rows
        self.total = total


class SweepBroken(AfsmcHilError):
    """A sweep whose executor failed (not a run: those are failed rows) before its last run."""

    def __init__(self, rows: list[dict[str, Any]], total: int, reason: str) -> None:
        super().__init__(f"sweep stopped after {len(rows)} of {total} runs: {reason}")
        self.rows = rows
        self.total = total


def summarise(rows: Iterable[dict[str, Any]], controllers: Sequence[str]) -> list[dict[str, Any]]:
    """Per controller and metric: median, p95 (numpy's linear percentiles) and worst (max) over
    the runs that have the metric, the failure rate and the number of runs that ended in FAULT.
    A run that tracked but never settled has an infinite settling time, and a run that ended in
    FAULT is infinite in every metric (its figures are of the part that ran, often the few
    quiet cycles before it): each is the worst, and in the median and p95 as one."""
    table = list(rows)
    out: list[dict[str, Any]] = []
    for controller in controllers:
        mine = [r for r in table if r["controller"] == controller]
        failures = sum(bool(r["failed"]) for r in mine)
        faults = sum(ended_in_fault(r) for r in mine)
        for metric in METRIC_KEYS:
            values = sorted(_metric_values(mine, metric))
            out.append(
                {
                    "controller": controller,
                    "metric": metric,
                    "runs": len(mine),
                    "finite": sum(math.isfinite(v) for v in values),
                    "median": percentile(values, 50) if values else None,
                    "p95": percentile(values, 95) if values else None,
                    "worst": values[-1] if values else None,
                    "failure_rate": failures / len(mine) if mine else None,
                    "faults": faults,
                }
            )
    return out


def ended_in_fault(row: Mapping[str, Any]) -> bool:
    """Whether the run of `row` ended in FAULT, its figures of merit those of the part that ran."""
    return str(row.get("reason") or "").startswith(f"{DaemonState.FAULT.value}:")


def _metric_values(rows: Iterable[dict[str, Any]], metric: str) -> list[float]:
    values: list[float] = []
    for r in rows:
        value = r.get(metric)
        if ended_in_fault(r):
            values.append(math.inf)  # cut short: worse than any whole run, whatever it shows
        elif isinstance(value, int | float) and math.isfinite(value):
            values.append(float(value))
        elif metric == "settle_time_s" and value is None and _finite(r.get("rmse_m")):
            values.append(math.inf)  # it tracked, and never stayed in the band
    return values


def percentile(ordered: Sequence[float], q: float) -> float:
    """The q-th percentile of sorted values, interpolated linearly as numpy's default; a
    neighbour at +inf makes it +inf (numpy would give NaN)."""
    position = q / 100.0 * (len(ordered) - 1)
    low = math.floor(position)
    high = min(low + 1, len(ordered) - 1)
    fraction = position - low
    if fraction == 0.0 or ordered[low] == ordered[high]:
        return float(ordered[low])
    if math.isinf(ordered[high]):
        return math.inf
    # over all the values, as numpy does: over the two neighbours alone the fraction is
    # rounded again, and the figure can differ from numpy's in its last digit
    return float(np.percentile(ordered, q))


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Rows as CSV, columns in first-seen order; None as an empty cell."""
    columns: list[str] = []
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})
