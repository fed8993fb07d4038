"""``lilac report``: the statistics and figures of a folder of runs, on rliable (Agarwal et al., 2021).

For each environment and method: the interquartile mean (IQM) of the runs' final returns (the mean over
each run's last 10% of episodes) with a 95% stratified-bootstrap interval; the normalised score
(LILAC − SAC) / (oracle − SAC) with a bootstrap interval that resamples each method's runs independently;
the probability that a run of LILAC ends above a run of each other method; learning curves (IQM across runs
with interval bands) in the layout of the paper's Figure 4, and, for a rate sweep, the final return against
the rate (its Figure 5).

Runs are grouped by their folders: a sweep's ``<environment>/<method>/s<seed>`` names both; elsewhere a
folder ``<method>-s<seed>`` names the method and the environment is its id (with its keyword arguments).
A run counts once its ``episodes.csv`` reached the steps its ``config.json`` asked for.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lilac.io import atomic_write_bytes
from lilac.plot import COLORS, find_runs

#: The share of a run's last episodes whose mean return is its final return, as in the learning benchmarks.
FINAL_FRACTION = 0.1
#: Points of a learning curve, each the mean return of the episodes in its stretch of environment steps.
CURVE_POINTS = 40
#: A method whose runs are this many times longer than a panel's shortest is drawn as its final return (PPO).
LONG_BUDGET_FACTOR = 2.0
METHOD_ORDER = ("lilac", "sac", "oracle", "slac", "ppo")
SEED_FOLDER = re.compile(r"^s(\d+)$")
METHOD_SEED_FOLDER = re.compile(r"^(.+)-s(\d+)$")


class ReportError(ValueError):
    """A folder that cannot be reported, with a one-line message."""


@dataclass
class Run:
    folder: Path
    environment: str
    method: str
    algo: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    seed: int
    total_steps: int
    hyperparameters: Mapping[str, Any]
    steps: np.ndarray
    returns: np.ndarray

    @property
    def finished(self) -> bool:
        return len(self.steps) > 0 and self.steps[-1] >= self.total_steps

    @property
    def final_return(self) -> float:
        count = max(1, int(round(FINAL_FRACTION * len(self.returns))))
        return float(np.mean(self.returns[-count:]))

    @property
    def fall(self) -> float:
        """How far the run ends below its best: the best tenth's mean return (tenths of its episodes, in
        order) less the final tenth's; 0 for a run that ends at its best."""
        tenths = [block.mean() for block in np.array_split(self.returns, 10) if len(block)]
        return float(max(tenths) - tenths[-1])

    @property
    def below_random_phase(self) -> int | None:
        """Episodes after the random-action phase that return less than that phase's mean: a policy worse
        than acting at random. None for an algorithm without such a phase, or a run with no episode in it."""
        random_steps = self.hyperparameters.get("random_steps")
        random_phase = self.steps <= (random_steps or 0)
        if not random_steps or not random_phase.any():
            return None
        return int((self.returns[self.after_random_phase] < self.returns[random_phase].mean()).sum())

    @property
    def after_random_phase(self) -> np.ndarray:
        """Which episodes began once the random-action phase was over (all, for an algorithm without one)."""
        started = self.steps - np.diff(self.steps, prepend=0.0)
        return started >= self.hyperparameters.get("random_steps", 0)


def environment_name(env_id: str, env_kwargs: Mapping[str, Any]) -> str:
    short = env_id.removeprefix("lilac/").removesuffix("-v0")
    if not env_kwargs:
        return short
    return f"{short} {json.dumps(dict(env_kwargs), sort_keys=True, separators=(',', ':'))}"


def read_run(folder: Path) -> Run:
    try:
        config = json.loads((folder / "config.json").read_text())
        with open(folder / "episodes.csv", newline="") as handle:
            rows = [row for row in csv.DictReader(handle) if row.get("return") not in (None, "")]
        steps = np.array([float(r["env_steps"]) for r in rows])
        returns = np.array([float(r["return"]) for r in rows])
        env_id, env_kwargs, algo = config["env_id"], config["env_kwargs"], config["algo"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ReportError(f"cannot read the run in {folder} ({type(error).__name__}: {error})") from None
    seed_match, method_match = SEED_FOLDER.match(folder.name), METHOD_SEED_FOLDER.match(folder.name)
    if seed_match:
        method, environment = folder.parent.name, folder.parent.parent.name
    else:
        method = method_match.group(1) if method_match else algo
        # `lilac train`'s default folder, <env>-<algo>-s<seed>, names its algorithm last.
        method = algo if method.endswith(f"-{algo}") else method
        environment = environment_name(env_id, env_kwargs)
    return Run(folder, environment, method, algo, env_id, env_kwargs, int(config.get("seed", 0)),
               int(config.get("total_steps", 0)), trained_hyperparameters(folder, config), steps, returns)


def trained_hyperparameters(folder: Path, config: Mapping[str, Any]) -> Mapping[str, Any]:
    """The run's hyperparameters in today's version; as recorded where they no longer load (a run of an
    option that left the code stays the record of what it ran)."""
    from lilac.runconfig import RunError, load_stored_run

    try:
        return load_stored_run(folder).config["hyperparameters"]
    except RunError:
        return config.get("hyperparameters", {})


def read_runs(root: Path) -> tuple[list[Run], list[Run]]:
    """The finished and the unfinished runs at or below ``root``."""
    try:
        folders = find_runs([root])
    except FileNotFoundError as error:
        raise ReportError(str(error)) from None
    runs = [read_run(folder) for folder in folders]
    finished = [r for r in runs if r.finished]
    if not finished:
        raise ReportError(f"no finished run under {root} ({len(runs)} run(s) still short of their steps); "
                          f"a run counts once its episodes.csv reaches the steps its config.json asks for")
    return finished, [r for r in runs if not r.finished]


def method_order(methods: Sequence[str]) -> list[str]:
    rank = {name: k for k, name in enumerate(METHOD_ORDER)}
    return sorted(methods, key=lambda m: (rank.get(m, len(rank)), m))


def configuration(run: Run) -> str:
    """What must agree between the runs of one group: all of a run's configuration but its seed."""
    return json.dumps([run.env_id, run.env_kwargs, run.algo, run.total_steps, run.hyperparameters],
                      sort_keys=True, default=str)


def grouped(runs: Sequence[Run]) -> dict[str, dict[str, list[Run]]]:
    """{environment: {method: runs}} in the order the runs were found, methods in the paper's order. Runs that
    share a group differ in their seed alone: two grids of other budgets or settings under one folder are
    refused, not pooled."""
    table: dict[str, dict[str, list[Run]]] = {}
    for run in runs:
        group = table.setdefault(run.environment, {}).setdefault(run.method, [])
        if group and configuration(group[0]) != configuration(run):
            raise ReportError(f"{group[0].folder} and {run.folder} are both {run.environment}/{run.method} "
                              f"but are configured differently (steps, settings or environment); report "
                              f"them from separate folders")
        if any(other.seed == run.seed for other in group):
            twin = next(other for other in group if other.seed == run.seed)
            raise ReportError(f"{twin.folder} and {run.folder} are both {run.environment}/{run.method} "
                              f"with seed {run.seed}; report them from separate folders")
        group.append(run)
    return {env: {m: sorted(methods[m], key=lambda r: r.seed) for m in method_order(list(methods))}
            for env, methods in table.items()}


# -- statistics (rliable) ----------------------------------------------------------------------------


@contextlib.contextmanager
def seeded_draws(seed: int) -> Iterator[None]:
    """The global NumPy generator seeded inside the block and given back its state after it: rliable's
    stratified bootstraps draw their resamples from ``np.random`` (whatever random_state says), so this is
    what makes an interval the same in every report of the same runs."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _rliable() -> tuple[Any, Any]:
    try:
        from rliable import library, metrics
    except ImportError as error:
        raise ReportError(f"lilac report needs rliable (pip install 'rliable>=1.2' 'pandas<3'): "
                          f"{error}") from None
    return library, metrics


def iqm_interval(scores: np.ndarray, reps: int, seed: int = 0) -> tuple[float, float, float]:
    """IQM of ``scores`` (one per run) and its 95% stratified-bootstrap interval."""
    library, metrics = _rliable()
    with seeded_draws(seed):
        point, interval = library.get_interval_estimates(
            {"x": np.asarray(scores, dtype=float).reshape(-1, 1)},
            lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps)
    return float(point["x"][0]), float(interval["x"][0, 0]), float(interval["x"][1, 0])


def normalised_score(lilac: np.ndarray, sac: np.ndarray, oracle: np.ndarray, reps: int,
                     seed: int = 0) -> tuple[float, float, float] | None:
    """(LILAC − SAC) / (oracle − SAC) of the methods' mean final returns, with a 95% interval from
    resampling each method's runs independently; None when the oracle does not beat SAC (no scale)."""
    library, _ = _rliable()
    arrays = [np.asarray(a, dtype=float).reshape(-1, 1) for a in (lilac, sac, oracle)]
    if np.mean(arrays[2]) <= np.mean(arrays[1]):
        return None

    def score(lilac_runs: np.ndarray, sac_runs: np.ndarray, oracle_runs: np.ndarray) -> np.ndarray:
        span = np.mean(oracle_runs) - np.mean(sac_runs)
        return np.array([(np.mean(lilac_runs) - np.mean(sac_runs)) / span if span != 0 else np.nan])

    with seeded_draws(seed):
        point, interval = library.get_interval_estimates({"score": arrays}, score, reps=reps)
    return float(point["score"][0]), float(interval["score"][0, 0]), float(interval["score"][1, 0])


def improvement_probability(x: np.ndarray, y: np.ndarray, reps: int,
                            seed: int = 0) -> tuple[float, float, float]:
    """P(a run of x ends above a run of y) (ties count half), with its 95% interval."""
    library, metrics = _rliable()
    pair = [np.asarray(x, dtype=float).reshape(-1, 1), np.asarray(y, dtype=float).reshape(-1, 1)]
    with seeded_draws(seed):
        point, interval = library.get_interval_estimates(
            {"p": pair}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=reps)
    return float(point["p"][0]), float(interval["p"][0, 0]), float(interval["p"][1, 0])


def binned_returns(run: Run, edges: np.ndarray) -> np.ndarray:
    """The mean return of the episodes ending in each stretch ``(edges[k], edges[k+1]]`` of steps (an empty
    stretch repeats the last value)."""
    values = np.empty(len(edges) - 1)
    last = run.returns[0]
    for k in range(len(edges) - 1):
        inside = (run.steps > edges[k]) & (run.steps <= edges[k + 1])
        last = float(np.mean(run.returns[inside])) if inside.any() else last
        values[k] = last
    return values


def curve(runs: Sequence[Run], end: float, reps: int, seed: int = 0) -> dict[str, list[float]]:
    """IQM across runs of the binned returns, with 95% bands, at ``CURVE_POINTS`` points up to ``end``."""
    from scipy.stats import trim_mean

    library, _ = _rliable()
    edges = np.linspace(0.0, end, CURVE_POINTS + 1)
    scores = np.stack([binned_returns(r, edges) for r in runs])[:, None, :]  # (runs, 1 task, points)

    def per_point(x: np.ndarray) -> np.ndarray:
        # rliable's aggregate_iqm (a 25% trimmed mean over runs and tasks), at every point in one call.
        return trim_mean(x.reshape(-1, x.shape[-1]), proportiontocut=0.25, axis=0)

    with seeded_draws(seed):
        point, interval = library.get_interval_estimates({"c": scores}, per_point, reps=reps)
    return {"steps": edges[1:].tolist(), "iqm": point["c"].tolist(), "low": interval["c"][0].tolist(),
            "high": interval["c"][1].tolist()}


# -- what each method ran ----------------------------------------------------------------------------


def settings_beyond_defaults(run: Run) -> dict[str, Any]:
    """The run's hyperparameters that differ from today's defaults for its environment and algorithm."""
    from lilac.presets import resolve_config

    try:
        defaults = vars(resolve_config(run.env_id, run.algo))
    except (ValueError, TypeError):
        return dict(run.hyperparameters)
    return {k: v for k, v in run.hyperparameters.items() if defaults.get(k) != v}


def describe_settings(settings: Mapping[str, Any], algo: str) -> str:
    if not settings:
        switches = " and the recommended switches" if algo == "lilac" else ""
        return f"defaults (its environment's Appendix B entry{switches})"
    return ", ".join(f"`{k}={json.dumps(v)}`" for k, v in sorted(settings.items()))


# -- the report ----------------------------------------------------------------------------------


def rate_of(run: Run) -> float | None:
    rate = run.env_kwargs.get("rate") if isinstance(run.env_kwargs, Mapping) else None
    return float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) else None


def rate_sweep(table: Mapping[str, Mapping[str, list[Run]]]) -> dict[str, float] | None:
    """{environment: rate} when the environments are one task at several rates (Figure 5), else None."""
    rates, tasks = {}, set()
    for env, methods in table.items():
        run = next(iter(methods.values()))[0]
        rate = rate_of(run)
        if rate is None:
            return None
        rates[env] = rate
        tasks.add((run.env_id, json.dumps({k: v for k, v in run.env_kwargs.items() if k != "rate"},
                                          sort_keys=True)))
    return rates if len(tasks) == 1 and len(set(rates.values())) >= 2 else None


def analyse(table: Mapping[str, Mapping[str, list[Run]]], reps: int) -> dict[str, Any]:
    environments: dict[str, Any] = {}
    for env, methods in table.items():
        entry: dict[str, Any] = {"methods": {}, "normalised_score": {}, "improvement": {}}
        finals = {m: np.array([r.final_return for r in runs]) for m, runs in methods.items()}
        for method, runs in methods.items():
            iqm, low, high = iqm_interval(finals[method], reps)
            entry["methods"][method] = {
                "algo": runs[0].algo, "iqm": iqm, "ci": [low, high], "seeds": [r.seed for r in runs],
                "final_returns": finals[method].tolist(), "steps": int(max(r.steps[-1] for r in runs)),
                "settings": settings_beyond_defaults(runs[0]), "falls": falls(runs)}
        by_algo = {runs[0].algo: m for m, runs in reversed(list(methods.items()))}
        sac, oracle = by_algo.get("sac"), by_algo.get("oracle")
        for method, runs in methods.items():
            if runs[0].algo != "lilac":
                continue
            if sac and oracle:
                score = normalised_score(finals[method], finals[sac], finals[oracle], reps)
                entry["normalised_score"][method] = (None if score is None
                                                     else {"point": score[0], "ci": list(score[1:])})
            entry["improvement"][method] = {
                other: dict(zip(("point", "low", "high"),
                                improvement_probability(finals[method], finals[other], reps)))
                for other in methods if other != method}
        environments[env] = entry
    return environments


def falls(runs: Sequence[Run]) -> dict[str, Any]:
    """The runs' falls from their best tenth (IQM and maximum) and their episodes below the random phase."""
    values = np.array([r.fall for r in runs])
    below = [r.below_random_phase for r in runs]
    return {"fall_iqm": float(iqm_point(values)), "fall_max": float(values.max()), "falls": values.tolist(),
            "below_random_phase": None if None in below else int(sum(below)),
            "episodes_after_random_phase": int(sum(r.after_random_phase.sum() for r in runs))}


def iqm_point(values: np.ndarray) -> float:
    """The interquartile mean of one set of runs (rliable's, for a single task)."""
    _, metrics = _rliable()
    return float(metrics.aggregate_iqm(values.reshape(-1, 1)))


def curves(table: Mapping[str, Mapping[str, list[Run]]], reps: int) -> dict[str, dict[str, Any]]:
    """Per environment, each method's curve over the panel's span, or its final IQM if its budget is long."""
    result: dict[str, dict[str, Any]] = {}
    for env, methods in table.items():
        ends = {m: float(min(r.steps[-1] for r in runs)) for m, runs in methods.items()}
        span = min(ends.values())
        result[env] = {}
        for method, runs in methods.items():
            if ends[method] > LONG_BUDGET_FACTOR * span:
                result[env][method] = {"final_only": True, "steps": ends[method],
                                       "iqm": iqm_interval(np.array([r.final_return for r in runs]), reps)[0]}
            else:
                result[env][method] = {"final_only": False, **curve(runs, span, reps)}
    return result


def color(method: str, algo: str) -> str | None:
    return COLORS.get(method, COLORS.get(algo))


def plot_learning_curves(table: Mapping[str, Mapping[str, list[Run]]], drawn: Mapping[str, Any],
                         out: Path) -> list[Path]:
    from matplotlib.figure import Figure

    envs = list(drawn)
    columns = min(len(envs), 5)
    rows = math.ceil(len(envs) / columns)
    # Wide enough for the legend of five methods beneath even a single panel. A Figure of its own, not
    # pyplot's: drawing a report leaves the caller's backend and open figures as they were.
    fig = Figure(figsize=(max(4.2 * columns, 8.0), 3.4 * rows))
    axes = fig.subplots(rows, columns, squeeze=False)
    for ax, env in zip(axes.flat, envs):
        for method, line in drawn[env].items():
            algo = table[env][method][0].algo
            tint, count = color(method, algo), len(table[env][method])
            if line["final_only"]:
                ax.axhline(line["iqm"], color=tint, linestyle="--",
                           label=f"{method} (final at {line['steps'] / 1e3:.0f}k steps)")
            else:
                steps = np.asarray(line["steps"])
                ax.plot(steps, line["iqm"], color=tint, label=f"{method} ({count} run{'s' * (count > 1)})")
                ax.fill_between(steps, line["low"], line["high"], color=tint, alpha=0.2)
        ax.set_title(env, fontsize="medium")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(envs):]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel("episode return (IQM, 95% CI)")
    handles: dict[str, Any] = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label.split(" (")[0], handle)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=len(handles), frameon=False)
    fig.tight_layout(rect=(0, 0.08 if rows == 1 else 0.04, 1, 1))
    return save_both(fig, out / "learning_curves")


def plot_rate_sweep(table: Mapping[str, Mapping[str, list[Run]]], rates: Mapping[str, float],
                    environments: Mapping[str, Any], out: Path) -> list[Path]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3.6))
    ax = fig.subplots()
    methods = method_order(sorted({m for env in table.values() for m in env}))
    for method in methods:
        points = sorted((rates[env], environments[env]["methods"][method]) for env in table
                        if method in environments[env]["methods"])
        x = [p[0] for p in points]
        y = np.array([p[1]["iqm"] for p in points])
        low = y - np.array([p[1]["ci"][0] for p in points])
        high = np.array([p[1]["ci"][1] for p in points]) - y
        algo = next(table[env][method][0].algo for env in table if method in table[env])
        ax.errorbar(x, y, yerr=[low, high], marker="o", capsize=3, color=color(method, algo), label=method)
    ax.set_xlabel("rate of change (radians per episode)")
    ax.set_ylabel("final return (IQM, 95% CI)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_both(fig, out / "rate_of_change")


def save_both(fig: Any, stem: Path) -> list[Path]:
    """The figure as PNG and SVG, each written whole."""
    import io

    paths = []
    for suffix, options in ((".png", {"dpi": 130}), (".svg", {})):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=suffix[1:], **options)
        path = stem.with_suffix(suffix)
        atomic_write_bytes(path, buffer.getvalue())
        paths.append(path)
    return paths


def format_interval(point: float, low: float, high: float, digits: int = 2) -> str:
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown(root: Path, environments: Mapping[str, Any], unfinished: Sequence[Run], figures: Sequence[Path],
             reps: int) -> str:
    methods = method_order(sorted({m for env in environments.values() for m in env["methods"]}))
    lilacs = [m for m in methods
              if any(env["methods"].get(m, {}).get("algo") == "lilac" for env in environments.values())]
    lines = [f"# Report of `{root}`", "",
             f"Final return: the mean over each run's last {FINAL_FRACTION:.0%} of episodes. Each cell is "
             f"the IQM across runs with its 95% stratified-bootstrap interval ({reps} resamples, rliable). "
             f"The score is (LILAC − SAC) / (oracle − SAC) of the mean final returns: 0 is SAC, 1 the "
             f"oracle.", ""]
    for figure in figures:
        if figure.suffix == ".png":
            lines += [f"![{figure.stem}]({figure.name})", ""]
    header = ["environment", *methods, *[f"score of {m}" for m in lilacs]]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for env, entry in environments.items():
        cells = [env]
        for method in methods:
            stats = entry["methods"].get(method)
            cells.append("" if stats is None else
                         f"{format_interval(stats['iqm'], *stats['ci'])} (n={len(stats['seeds'])})")
        for method in lilacs:
            score = entry["normalised_score"].get(method)
            cells.append("—" if score is None else format_interval(score["point"], *score["ci"]))
        lines.append("| " + " | ".join(cells) + " |")
    for method in lilacs:
        others = [m for m in methods if m != method]
        if not others:  # a folder of one method has nothing to compare it with
            continue
        lines += ["",
                  f"Probability that a run of {method} ends above a run of each method (95% interval):", "",
                  "| environment | " + " | ".join(others) + " |", "|" + "---|" * (len(others) + 1)]
        for env, entry in environments.items():
            row = entry["improvement"].get(method, {})
            lines.append(f"| {env} | " + " | ".join(
                format_interval(row[o]["point"], row[o]["low"], row[o]["high"]) if o in row else ""
                for o in others) + " |")
    lines += ["", "Falls: each run's best tenth's mean return less its final tenth's (IQM across runs, and "
                  "the largest), and the episodes after the random phase that return less than its mean:", "",
              "| environment | method | fall IQM | largest fall | episodes below the random phase |",
              "|---|---|---|---|---|"]
    for env, entry in environments.items():
        for method, stats in entry["methods"].items():
            fall = stats["falls"]
            below = ("—" if fall["below_random_phase"] is None
                     else f"{fall['below_random_phase']} of {fall['episodes_after_random_phase']}")
            lines.append(f"| {env} | {method} | {fall['fall_iqm']:.2f} | {fall['fall_max']:.2f} | {below} |")
    lines += ["", "What each method ran (hyperparameters beyond today's defaults for its environment):", "",
              "| environment | method | algorithm | steps | seeds | settings |", "|---|---|---|---|---|---|"]
    for env, entry in environments.items():
        for method, stats in entry["methods"].items():
            settings = describe_settings(stats["settings"], stats["algo"])
            lines.append(f"| {env} | {method} | {stats['algo']} | {stats['steps']:,} | "
                         f"{', '.join(map(str, stats['seeds']))} | {settings} |")
    if unfinished:
        folders = (str(r.folder.relative_to(root)) if r.folder.is_relative_to(root) else str(r.folder)
                   for r in unfinished)
        lines += ["", f"Not counted, still short of their steps: {', '.join(folders)}."]
    return "\n".join(lines) + "\n"


def write_report(root: Path, out: Path, reps: int = 2000) -> Path:
    """Read every finished run under ``root``; write report.md, report.json and the figures to ``out``."""
    root, out = Path(root), Path(out)
    if reps < 100:
        raise ReportError(f"--reps must be at least 100 for a 95% interval, got {reps}")
    finished, unfinished = read_runs(root)
    table = grouped(finished)
    environments = analyse(table, reps)
    out.mkdir(parents=True, exist_ok=True)
    drawn = curves(table, reps)
    figures = plot_learning_curves(table, drawn, out)
    rates = rate_sweep(table)
    if rates:
        figures += plot_rate_sweep(table, rates, environments, out)
    document = {"root": str(root), "final_fraction": FINAL_FRACTION, "reps": reps,
                "environments": environments, "rates": rates, "curves": drawn,
                "unfinished": [str(r.folder) for r in unfinished], "figures": [f.name for f in figures]}
    atomic_write_bytes(out / "report.json", (json.dumps(document, indent=2) + "\n").encode())
    atomic_write_bytes(out / "report.md", markdown(root, environments, unfinished, figures, reps).encode())
    return out
