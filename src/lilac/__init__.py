"""lilac: deep reinforcement learning amidst lifelong non-stationarity."""

from lilac import envs  # noqa: F401  (registers the lilac/* environments with Gymnasium)

__version__ = "0.1.0"


def load(run, device: str = "cpu", threads: int = 1):
    """The trained agent of a run folder, for acting in a loop of one's own (``lilac.policy``)."""
    from lilac.policy import load as load_run

    return load_run(run, device, threads)
