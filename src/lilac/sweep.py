"""``lilac sweep``: train every cell of an experiment grid, on a local pool of processes or on Ray.

Each cell is an ordinary run folder, ``OUT/<environment>/<method>/s<seed>``, trained by
:func:`lilac.train.train`. A cell whose ``episodes.csv`` has reached its steps is done and skipped (so a
grid's committed ``config.json`` and ``episodes.csv`` count, with no checkpoint); a cell with a
``config.json`` is resumed from its checkpoint (or started over when it has none); a cell that fails is
recorded with its error in ``OUT/sweep.json`` and the others go on. Interrupting the sweep (Ctrl-C, or
killing it) loses at most each running cell's work since its last checkpoint: the same command finishes
the grid.

A cell is trained by at most one process at a time: its worker holds an exclusive lock on
``<cell>/.lock`` while it trains. A sweep passes over the cells another process holds (a second sweep over
the same folder, on this machine or another that shares it), trains the free ones, and only then waits
for the held ones, each of which it finds done or takes over where it stopped.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import fnmatch
import json
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from lilac.experiments import Cell, Experiment
from lilac.io import atomic_write_bytes

BACKENDS = ("local", "ray")
STATE_FILE = "sweep.json"
LOG_NAME = "train.log"


class SweepError(RuntimeError):
    """A sweep that cannot start, with a one-line message for the user."""


class CellHeld(Exception):
    """Another process holds the cell's lock: it is training that cell now."""


@dataclass(frozen=True)
class SweepOptions:
    out: Path
    scale: str | None = None
    jobs: int = 0
    backend: str = "local"
    ray_address: str | None = None
    only: tuple[str, ...] = ()
    seeds: tuple[int, ...] = ()
    threads: int = 1
    checkpoint_interval_s: float = 120.0


def env_steps_logged(folder: Path) -> list[int]:
    """Environment steps of each complete row of ``folder/episodes.csv`` (none when there is no log)."""
    try:
        with open(folder / "episodes.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
    except FileNotFoundError:
        return []
    logged = []
    for row in rows:
        with contextlib.suppress(KeyError, TypeError, ValueError):
            logged.append(int(row["env_steps"]))
    return logged


def steps_logged(folder: Path) -> int:
    """Environment steps of the last complete row of ``folder/episodes.csv`` (0 when there is none)."""
    logged = env_steps_logged(folder)
    return logged[-1] if logged else 0


def last_logged(folder: Path) -> tuple[int, float | None]:
    """The environment steps and training seconds of the last complete row of ``folder/episodes.csv`` ((0,
    None) when there is none), read from the file's end: the progress line asks for every cell at each
    update, and a long cell's log runs to tens of thousands of rows."""
    try:
        with open(folder / "episodes.csv", "rb") as handle:
            header = handle.readline().decode().strip().split(",")
            handle.seek(0, os.SEEK_END)
            size = handle.tell()
            handle.seek(max(0, size - TAIL_BYTES))
            tail = handle.read().decode(errors="replace").split("\n")
    except FileNotFoundError:
        return 0, None
    # The last piece is partial or empty (each row ends in a newline), the first may be cut by the seek.
    for line in reversed(tail[1:-1] if size > TAIL_BYTES else tail[:-1]):
        row = dict(zip(header, line.strip().split(",")))
        with contextlib.suppress(KeyError, ValueError):
            return int(row["env_steps"]), float(row["wall_time_s"])
    # Rows wider than the tail (a log of thousands of columns): read the whole file.
    return (steps_logged(folder), wall_time_logged(folder)) if size > TAIL_BYTES else (0, None)


def wall_time_logged(folder: Path) -> float | None:
    """Training seconds the run's log reports (its last row's ``wall_time_s``), if any."""
    try:
        with open(folder / "episodes.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        return float(rows[-1]["wall_time_s"]) if rows else None
    except (FileNotFoundError, KeyError, TypeError, ValueError):
        return None


def cell_status(cell: Cell, root: Path) -> str:
    """'done' (its log reached its steps), 'partial' (a run folder to resume) or 'new'.

    A log that reached its steps with a checkpoint older than it is partial: the run stopped between its last
    row and its final checkpoint (a kill, a full disk), and resuming writes that checkpoint. A committed cell,
    with its log and no checkpoint, is done."""
    folder = cell.folder(root)
    if not (folder / "config.json").exists():
        return "new"
    if steps_logged(folder) < cell.total_steps:
        return "partial"
    checkpoint = folder / "checkpoint.pt"
    if checkpoint.exists() and checkpoint.stat().st_mtime_ns < (folder / "episodes.csv").stat().st_mtime_ns:
        return "partial"
    return "done"


def identity_mismatch(cell: Cell, root: Path) -> str | None:
    """Why the run in ``cell``'s folder is not the cell's run, or None when it is."""
    from lilac.runconfig import RunError, build_config, config_fingerprint, load_stored_run

    folder = cell.folder(root)
    try:
        stored = load_stored_run(folder).config
        expected, _ = build_config(cell_spec(cell))
    except (RunError, ValueError, TypeError) as error:
        return str(error)
    if config_fingerprint(stored) == config_fingerprint(expected):
        return None
    from lilac.runconfig import describe_differences

    return f"{folder} holds another run than the grid's cell ({describe_differences(stored, expected)})"


def budget_conflict(cell: Cell, root: Path) -> str | None:
    """Why training ``cell`` would lose the run of another budget in its folder, or None.

    A shorter run with a checkpoint is continued to the cell's steps (exactly, as ``--resume`` with a longer
    ``--total-steps``). A finished shorter run without one would start over, and a longer run, or one
    continued past the cell's steps, would be taken for the cell's."""
    from lilac.runconfig import RunError, read_config

    folder = cell.folder(root)
    try:
        budget = int(read_config(folder / "config.json")["total_steps"])
    except (RunError, KeyError, TypeError, ValueError):
        return None  # no readable budget: identity_mismatch names what is wrong with the folder
    logged = env_steps_logged(folder)
    reached = logged[-1] if logged else 0
    if budget > cell.total_steps:
        what = f"a run of {budget:,} steps"
    elif sum(steps >= cell.total_steps for steps in logged) > 1:  # a run of the cell's steps has one such row
        what = f"a run continued to {reached:,} steps"
    elif budget <= reached < cell.total_steps and not (folder / "checkpoint.pt").exists():
        what = f"a finished run of {budget:,} steps and no checkpoint to continue it from"
    else:
        return None
    return (f"{folder} holds {what}, not the {cell.total_steps:,} this scale asks: "
            f"sweep each scale into its own --out")


@contextlib.contextmanager
def cell_lock(folder: Path, wait: bool = True) -> Iterator[None]:
    """Hold ``folder/.lock`` exclusively: wait for any other process that trains this cell, or, with
    ``wait`` false, raise :class:`CellHeld` at once."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".lock", "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CellHeld(str(folder)) from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@contextlib.contextmanager
def output_to(path: Path) -> Iterator[None]:
    """Send this process's stdout and stderr (Python's and the simulators' C prints) to ``path``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "a") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def run_cell(cell: Mapping[str, Any], root: str, threads: int = 1, checkpoint_interval_s: float = 120.0,
             wait_if_held: bool = True) -> dict:
    """Train one cell to its steps (resuming it when its folder holds a run); the cell's outcome, whose
    state is 'held' when another process trains the cell and ``wait_if_held`` is false.

    Runs in a worker (a pool process or a Ray task): every error is returned as the cell's, never raised,
    so that one failing cell leaves the grid going. A worker that dies mid-cell leaves a resumable folder.
    """
    cell = Cell(**{**cell, "imports": tuple(cell.get("imports", ()))})
    folder = cell.folder(Path(root))
    try:
        return train_cell(cell, Path(root), folder, threads, checkpoint_interval_s, wait_if_held)
    except CellHeld:
        return {"state": "held"}
    except OSError as error:  # the folder, its lock or its log (a full disk, a filesystem without locks)
        return {"state": "failed", "error": f"cannot prepare {folder}: {error.strerror or error}"}


def cell_spec(cell: Cell, **settings: Any) -> Any:
    """The ``RunSpec`` that trains ``cell``, with the run's other ``settings`` (its folder, threads, ...)."""
    from lilac.runconfig import RunSpec

    return RunSpec(env_id=cell.env_id, algo=cell.algo, seed=cell.seed, total_steps=cell.total_steps,
                   env_kwargs=dict(cell.env_kwargs), overrides=dict(cell.overrides), preset=cell.preset,
                   imports=tuple(cell.imports), segment_steps=cell.segment_steps, **settings)


def train_cell(cell: Cell, root: Path, folder: Path, threads: int, checkpoint_interval_s: float,
               wait_if_held: bool) -> dict:
    from lilac.runconfig import RunError
    from lilac.train import train

    started = time.perf_counter()
    with cell_lock(folder, wait=wait_if_held), output_to(folder.parent / f"{folder.name}.{LOG_NAME}"):
        if cell_status(cell, root) == "done":
            return {"state": "done", "steps": steps_logged(folder), "wall_time_s": wall_time_logged(folder)}
        spec = cell_spec(cell, out=folder, checkpoint_interval_s=checkpoint_interval_s, threads=threads,
                         progress=False)
        try:
            train(spec, resume=(folder / "config.json").exists())
        except (RunError, ValueError, TypeError, OSError) as error:
            return {"state": "failed", "error": f"{type(error).__name__}: {error}",
                    "elapsed_s": round(time.perf_counter() - started, 1)}
        except Exception as error:  # a bug in one cell must not stop the grid; its log has the traceback
            import traceback

            traceback.print_exc()
            return {"state": "failed", "error": f"{type(error).__name__}: {error}",
                    "elapsed_s": round(time.perf_counter() - started, 1)}
    return {"state": "done", "steps": steps_logged(folder), "wall_time_s": wall_time_logged(folder)}


def selected_cells(experiment: Experiment, options: SweepOptions) -> list[Cell]:
    if options.seeds:
        experiment = replace(experiment, seeds=options.seeds)
    cells = experiment.cells(options.scale)
    if options.only:
        cells = [c for c in cells if any(fnmatch.fnmatchcase(c.key, pattern) for pattern in options.only)]
        if not cells:
            raise SweepError(f"--only {' '.join(options.only)} matches no cell; cells are named "
                             f"ENVIRONMENT/METHOD/sSEED, e.g. {experiment.cells(options.scale)[0].key}")
    return cells


class SweepState:
    """``OUT/sweep.json``: each cell's state, error and wall time.

    Every change is merged into the file as it stands, under an exclusive lock, so that two sweeps over the
    same folder (of other cells, or waiting on each other's) keep each other's entries."""

    def __init__(self, root: Path, experiment: Experiment, scale: str):
        self.root, self.path = root, root / STATE_FILE
        self.cells: dict[str, dict[str, Any]] = {}
        self.header = {"experiment": str(experiment.path), "description": experiment.description,
                       "scale": scale, "seeds": list(experiment.seeds)}

    def stored(self) -> dict[str, dict[str, Any]]:
        with contextlib.suppress(OSError, json.JSONDecodeError, AttributeError, TypeError):
            return dict(json.loads(self.path.read_text()).get("cells", {}))
        return {}

    def set(self, cell: Cell, **entry: Any) -> None:
        self.cells[cell.key] = {"environment": cell.environment, "method": cell.method, "seed": cell.seed,
                                "algo": cell.algo, "total_steps": cell.total_steps,
                                "command": cell.command(self.root), **entry}
        self.write()

    def write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path.with_name(f".{STATE_FILE}.lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            cells = {**self.stored(), **self.cells}
            document = {**self.header, "cells": dict(sorted(cells.items()))}
            atomic_write_bytes(self.path, (json.dumps(document, indent=2) + "\n").encode())


class Progress:
    """One line for the grid: cells done of all, running, failed, and the time left at the rates seen."""

    def __init__(self, cells: list[Cell], root: Path, jobs: int, stream: Any = None):
        self.cells, self.root, self.jobs, self.stream = cells, root, jobs, stream or sys.stderr
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def seconds_per_step(self) -> dict[str, float]:
        """Training seconds per environment step, by algorithm, over the cells that have logged any."""
        spent: dict[str, list[float]] = {}
        for cell in self.cells:
            steps, seconds = last_logged(cell.folder(self.root))
            if steps and seconds:
                pair = spent.setdefault(cell.algo, [0.0, 0.0])
                pair[0] += seconds
                pair[1] += steps
        return {algo: seconds / steps for algo, (seconds, steps) in spent.items()}

    def eta(self, states: Mapping[str, str]) -> str:
        rates = self.seconds_per_step()
        if not rates:
            return "ETA unknown until a cell has logged"
        fallback = max(rates.values())
        left = sum(max(0, c.total_steps - last_logged(c.folder(self.root))[0]) * rates.get(c.algo, fallback)
                   for c in self.cells if states.get(c.key) not in ("done", "failed"))
        return f"ETA {format_duration(left / max(1, self.jobs))}"

    def show(self, states: Mapping[str, str], final: bool = False) -> None:
        counts = {name: sum(1 for s in states.values() if s == name)
                  for name in ("done", "running", "submitted", "failed")}
        queued = f", {counts['submitted']} submitted to Ray" if counts["submitted"] else ""
        line = (f"sweep: {counts['done']}/{len(self.cells)} cells done, {counts['running']} running{queued}, "
                f"{counts['failed']} failed; {self.eta(states)}")
        end = "\n" if final or not self.tty else ""
        print(f"\r{line}\033[K" if self.tty else line, end=end, file=self.stream, flush=True)


def format_duration(seconds: float) -> str:
    minutes = int(round(seconds / 60))
    return f"{minutes // 60}h{minutes % 60:02d}m" if minutes >= 60 else f"{minutes}m"


def _die_with_parent() -> None:
    """Pool workers end when the sweep ends, however it ends (a kill -9 included): a cell whose sweep is
    gone must not go on training unseen while the next sweep waits on its lock."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    # Ctrl-C reaches the whole process group: the sweep decides, the workers end with it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: Times a cell is tried again after its worker died (the out-of-memory killer, a kill), as Ray's task
#: retries.
WORKER_RETRIES = 2
#: Bytes read from the end of a log for its last row: several rows of the widest log (LILAC's 40-d latents).
TAIL_BYTES = 16_384


def new_pool(jobs: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
                               initializer=_die_with_parent)


def stop_pool(pool: ProcessPoolExecutor) -> None:
    processes = getattr(pool, "_processes", None) or {}
    for process in list(processes.values()):
        with contextlib.suppress(OSError, AttributeError):
            process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def run_local(cells: list[Cell], options: SweepOptions, on_result: Callable[[Cell, dict], None],
              on_start: Callable[..., None]) -> None:
    """Each cell on a pool of ``options.jobs`` processes, one at a time per process.

    A cell another process holds goes to the back of the queue, to be waited for once the free cells are
    taken. A worker that dies breaks the whole pool (``concurrent.futures`` fails every running cell with
    it): the pool is then made anew and the cells it was running are queued again, to resume from their
    checkpoints, each at most ``WORKER_RETRIES`` times."""
    jobs = min(options.jobs or os.cpu_count() or 1, len(cells))
    pool = new_pool(jobs)
    pending: dict[Future, Cell] = {}
    queue = list(cells)
    held: set[str] = set()        # cells found held by another process: waited for when met again
    retries: dict[str, int] = {}
    try:
        while queue or pending:
            while queue and len(pending) < jobs:
                cell = queue.pop(0)
                future = pool.submit(run_cell, asdict(cell), str(options.out), options.threads,
                                     options.checkpoint_interval_s, cell.key in held)
                pending[future] = cell
                on_start(cell)
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            broken = False
            for future in finished:
                cell = pending.pop(future)
                if isinstance(future.exception(), BrokenProcessPool):
                    broken = True
                    retries[cell.key] = retries.get(cell.key, 0) + 1
                    if retries[cell.key] <= WORKER_RETRIES:
                        queue.insert(0, cell)
                        continue
                result = outcome(future.result)
                if result["state"] == "held":
                    held.add(cell.key)
                    queue.append(cell)
                    continue
                on_result(cell, result)
            if broken:
                # The pool fails its other running cells too, on their next wait; collect them now.
                for future, cell in list(pending.items()):
                    pending.pop(future)
                    queue.insert(0, cell)
                stop_pool(pool)
                pool = new_pool(jobs)
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def outcome(result: Callable[[], dict]) -> dict:
    """A worker's result, or its death as the cell's failure."""
    try:
        return result()
    except Exception as error:  # the worker process died (killed, out of memory)
        return {"state": "failed", "error": f"worker died: {type(error).__name__}: {error}"}


def run_ray(cells: list[Cell], options: SweepOptions, on_result: Callable[[Cell, dict], None],
            on_start: Callable[..., None]) -> None:
    """Each cell as one Ray task of ``options.threads`` CPUs, retried on another worker if its worker dies; a
    cell another process holds is submitted again, to wait for it, behind the others."""
    ray = import_ray()
    if options.ray_address and not options.out.is_absolute():
        raise SweepError(f"--out {options.out} is relative: on a Ray cluster every node writes the cells, so "
                         f"--out must be an absolute path on a filesystem all nodes share")
    if options.ray_address and not reachable(options.ray_address):
        raise SweepError(f"cannot reach the Ray cluster at {options.ray_address!r}: nothing answers there "
                         f"(start it with `ray start --head`, or pass the address it printed)")
    # A local Ray gets room for --jobs cells of --threads CPUs each: a task asking for more CPUs than the
    # instance has would wait for ever.
    local_cpus = (options.jobs or os.cpu_count() or 1) * options.threads
    # Ray's workers run at niceness 15; on a machine shared with other work a local Ray's cells would crawl
    # where the local backend's run at the sweep's own priority. A cluster's nodes keep their own setting.
    init = ({"address": options.ray_address} if options.ray_address
            else {"num_cpus": local_cpus, "_system_config": {"worker_niceness": 0}})
    try:
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **init)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as error:
        where = f"the Ray cluster at {options.ray_address!r}" if options.ray_address else "a local Ray"
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise SweepError(f"cannot start or reach {where}: {first_line}") from None
    try:
        task = ray.remote(num_cpus=options.threads, max_retries=WORKER_RETRIES)(run_cell)
        pending = {}

        def submit(cell: Cell, wait_if_held: bool) -> None:
            # Ray schedules the tasks: a cell is submitted, not yet running, until its result says otherwise.
            pending[task.remote(asdict(cell), str(options.out), options.threads,
                                options.checkpoint_interval_s, wait_if_held)] = cell
            on_start(cell, "submitted")

        for cell in cells:
            submit(cell, False)
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                cell, result = pending.pop(ref), outcome(lambda ref=ref: ray.get(ref))
                if result["state"] == "held":
                    submit(cell, True)
                else:
                    on_result(cell, result)
    except BaseException:
        for ref in list(locals().get("pending", {})):
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        ray.shutdown()


def reachable(address: str, timeout_s: float = 5.0) -> bool:
    """Whether a TCP connection to a HOST:PORT address (``ray://`` or not) opens within ``timeout_s``; other
    addresses ('auto', which Ray resolves from this machine's session files) count as reachable. Ray's own
    client retries an address that nothing answers for minutes."""
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        return True
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise SweepError("the ray backend needs Ray: pip install 'lilac[ray]'") from None
    return ray


def dry_run(cells: list[Cell], root: Path, stream: Any = None) -> None:
    """Print each cell, its state and the command that trains it alone."""
    stream = stream or sys.stdout
    statuses = [cell_status(cell, root) for cell in cells]
    for cell, status in zip(cells, statuses):
        command = cell.command(root, resume=status == "partial")
        print(f"{cell.key} [{status}]: {command}", file=stream)
    counts = {s: statuses.count(s) for s in ("done", "partial", "new")}
    print(f"{len(cells)} cells: {counts['done']} done, {counts['partial']} to resume, "
          f"{counts['new']} to start", file=stream)


def sweep(experiment: Experiment, options: SweepOptions, stream: Any = None) -> dict[str, str]:
    """Run every selected cell not yet done; each cell's final state ('done' or 'failed')."""
    stream = stream or sys.stderr
    if options.backend not in BACKENDS:
        raise SweepError(f"unknown backend {options.backend!r}; available: {list(BACKENDS)}")
    if options.jobs < 0 or options.threads <= 0:
        raise SweepError(f"--jobs must be at least 1 (or 0 for the cores) and --threads positive, "
                         f"got {options.jobs} and {options.threads}")
    if options.backend == "ray":
        import_ray()
    cells = selected_cells(experiment, options)
    root = options.out
    scale = options.scale or experiment.default_scale
    state = SweepState(root, experiment, scale)
    states: dict[str, str] = {}
    todo = []
    for cell in cells:
        status = cell_status(cell, root)
        mismatch = (identity_mismatch(cell, root) or budget_conflict(cell, root)) if status != "new" else None
        if mismatch:
            states[cell.key] = "failed"
            state.set(cell, state="failed", error=mismatch)
        elif status == "done":
            states[cell.key] = "done"
            state.set(cell, state="done", steps=steps_logged(cell.folder(root)),
                      wall_time_s=wall_time_logged(cell.folder(root)))
        else:
            todo.append(cell)
    jobs = options.jobs or os.cpu_count() or 1
    progress = Progress(cells, root, jobs, stream)

    def on_start(cell: Cell, status: str = "running") -> None:
        states[cell.key] = status
        state.set(cell, state=status)
        if progress.tty:
            progress.show(states)

    def on_result(cell: Cell, result: dict) -> None:
        states[cell.key] = result["state"]
        state.set(cell, **result)
        if result["state"] == "failed":
            print(f"\nsweep: {cell.key} failed: {result['error']}", file=stream, flush=True)
        progress.show(states)

    if progress.tty:
        progress.show(states)
    if todo:
        runner = run_local if options.backend == "local" else run_ray
        try:
            runner(todo, options, on_result, on_start)
        except KeyboardInterrupt:
            for key, value in states.items():
                if value in ("running", "submitted"):
                    state.cells[key]["state"] = "interrupted"
            state.write()
            raise
    if progress.tty:
        progress.show(states, final=True)
    return states


def failed_cells(states: Mapping[str, str]) -> list[str]:
    return sorted(key for key, value in states.items() if value == "failed")


def summary_line(states: Mapping[str, str], root: Path) -> str:
    failed = failed_cells(states)
    if failed:
        return (f"{len(failed)} of {len(states)} cells failed ({', '.join(failed[:3])}"
                f"{', …' if len(failed) > 3 else ''}); their errors are in {root / STATE_FILE} and their "
                f"logs beside them. Run the same command again to retry them")
    return f"all {len(states)} cells done in {root}"

