"""`lilac sweep --backend ray` on a Ray of two nodes started as a cluster is (``ray start``), one worker
killed mid-cell: every cell's rows are the local backend's."""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from lilac.sweep import SweepOptions, sweep
from tests.runs import rows
from tests.test_sweep import grid

pytest.importorskip("ray")
RAY = str(Path(sys.executable).with_name("ray"))


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def processes_marked(marker: str) -> list[int]:
    """The processes whose environment carries ``marker``: every process of the cluster, since `ray start`'s
    daemons inherit its environment and pass it on to the workers they start."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if f"LILAC_TEST_CLUSTER={marker}".encode() in (entry / "environ").read_bytes().split(b"\0"):
                found.append(int(entry.name))
        except OSError:
            continue
    return found


def command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="finds the cluster's processes in /proc")
def test_a_two_node_cluster_sweeps_the_local_rows_through_a_killed_worker(tmp_path):
    experiment = grid(tmp_path, methods=("sac",), seeds=(0, 1, 2, 3), steps=3000)
    local = sweep(experiment, SweepOptions(out=tmp_path / "local", jobs=2))
    marker = secrets.token_hex(8)
    token = tmp_path / "ray-token"
    token.write_text(secrets.token_hex(32))
    # Ray's workers run at niceness 15 by default, starved beside the suite's other processes on a small
    # machine; a cluster of dedicated nodes keeps the default.
    env = {**os.environ, "LILAC_TEST_CLUSTER": marker, "RAY_AUTH_TOKEN_PATH": str(token),
           "RAY_worker_niceness": "0"}
    port = free_port()
    common = ["--num-cpus", "1", "--disable-usage-stats"]
    # Ray's sockets live in its temporary folder, whose paths must stay within AF_UNIX's 107 bytes.
    scratch = Path(tempfile.mkdtemp(prefix="lilac-ray-"))
    try:
        subprocess.run([RAY, "start", "--head", "--port", str(port), "--include-dashboard=false",
                        "--temp-dir", str(scratch / "head"), *common], env=env, check=True,
                       capture_output=True, timeout=120)
        subprocess.run([RAY, "start", "--address", f"127.0.0.1:{port}", "--temp-dir", str(scratch / "worker"),
                        *common], env=env, check=True, capture_output=True, timeout=120)
        out = (tmp_path / "cluster").resolve()
        driver = subprocess.Popen([sys.executable, "-m", "lilac.cli", "sweep", str(experiment.path), "--out",
                                   str(out), "--backend", "ray", "--ray-address", "auto",
                                   "--checkpoint-interval", "0.5"],
                                  env={**env, "RAY_ADDRESS": f"127.0.0.1:{port}"}, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        killed = None
        deadline = time.monotonic() + 300
        while killed is None and driver.poll() is None and time.monotonic() < deadline:
            running = [pid for pid in processes_marked(marker)
                       if command_line(pid).startswith("ray::run_cell")]
            started = [cell for cell in experiment.cells() if (cell.folder(out) / "episodes.csv").exists()
                       and len(rows(cell.folder(out))) >= 20]
            if running and started:
                os.kill(running[0], signal.SIGKILL)
                killed = running[0]
            time.sleep(0.05)
        output, _ = driver.communicate(timeout=600)
        assert killed is not None, output
        assert driver.returncode == 0, output
        assert "all 4 cells done" in output
        for cell in experiment.cells():
            assert rows(cell.folder(out)) == rows(cell.folder(tmp_path / "local")), cell.key
        assert set(local.values()) == {"done"}
    finally:
        for pid in processes_marked(marker):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(scratch, ignore_errors=True)
    assert processes_marked(marker) == []
