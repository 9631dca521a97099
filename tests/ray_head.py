"""A real `ray start --head` on loopback (the README's head command, on free ports), for tests.

The head runs in its own PID namespace (``unshare``), so that its `ray stop` stops this head only and
not the other Ray instances of this machine (`ray stop` stops every Ray process it can see).
"""

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def can_unshare() -> bool:
    return (
        shutil.which("unshare") is not None
        and subprocess.run(["unshare", "-Urpf", "--mount-proc", "true"], capture_output=True).returncode == 0
    )


def head_command(ports: dict, temp_dir: Path) -> str:
    return (
        f"ray start --head --node-ip-address=127.0.0.1 --dashboard-host=127.0.0.1 --num-cpus=2 "
        f"--disable-usage-stats --port={ports['gcs']} --dashboard-port={ports['dashboard']} "
        f"--ray-client-server-port={ports['client']} --dashboard-agent-listen-port={ports['agent']} "
        f"--temp-dir={temp_dir}"
    )


class LoopbackHead:
    def __init__(self):
        self.tmp = Path(tempfile.mkdtemp(prefix="rh", dir="/tmp"))  # short: Ray's socket paths
        self.temp_dir = self.tmp / "ray"
        self.ports = {k: free_port() for k in ("gcs", "dashboard", "client", "agent")}
        self.address = f"http://127.0.0.1:{self.ports['dashboard']}"
        bin_dir = str(Path(sys.executable).parent)
        self.env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "PATH": f"{bin_dir}:{os.environ['PATH']}",
            "RAY_TMPDIR": str(self.tmp),
        }  # `--address auto` finds this head's address file
        t = self.tmp
        script = (
            f"{head_command(self.ports, self.temp_dir)} > {t}/start.log 2>&1; touch {t}/started; "
            f"while [ ! -e {t}/stop ]; do sleep 0.3; done; ray stop > {t}/stop.log 2>&1; "
            # processes that are already exiting get 120 s to be gone: multiprocessing's resource
            # tracker, and the dashboard's forkserver, end only after the last process that used
            # them has died, which on a loaded 2-core host took over 10 s, and a worker beside a
            # CPU burner was still tearing its memory down (running, its command line gone) 30 s on
            f"for i in $(seq 600); do ps -eo pid=,stat=,etimes=,args= | grep -v -e ' ps -eo' -e ' sleep ' -e ' grep '"
            # (this script's own line, pid 1, is dropped by the first pattern: its text holds it)
            f" -e ' seq ' | grep -v '^ *1 ' > {t}/after_stop.txt; [ ! -s {t}/after_stop.txt ] && break; "
            f"sleep 0.2; done; "
            f'python -c \'import ray; ray.init(address="local", num_cpus=1, include_dashboard=False, '
            f'_temp_dir="{self.temp_dir}"); ray.shutdown()\' > {t}/next_init.log 2>&1; '
            f"echo $? > {t}/next_init.rc"
        )
        self.proc = subprocess.Popen(
            ["unshare", "-Urpf", "--mount-proc", "bash", "-c", script],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 120
        while not (t / "started").exists():
            assert self.proc.poll() is None and time.monotonic() < deadline, (t / "start.log").read_text()
            time.sleep(0.3)

    def pids(self) -> set[int]:
        """The head's processes (all descendants of the namespace), as this machine numbers them."""
        return {p.pid for p in psutil.Process(self.proc.pid).children(recursive=True)}

    def stop(self) -> dict:
        """`ray stop` in the head's namespace; what was left, and how the next `ray.init` went."""
        (self.tmp / "stop").touch()
        self.proc.wait(timeout=600)  # `ray stop`, up to 120 s for exiting processes, one `ray.init`
        left = [
            line
            for line in (self.tmp / "after_stop.txt").read_text().splitlines()
            if "ps -eo" not in line and not line.strip().startswith("1 ")
        ]
        return {
            "left": left,
            "next_init_rc": int((self.tmp / "next_init.rc").read_text()),
            "next_init_log": (self.tmp / "next_init.log").read_text(),
        }

    def cleanup(self) -> None:
        if self.proc.poll() is None:
            (self.tmp / "stop").touch()
            try:
                self.proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        shutil.rmtree(self.tmp, ignore_errors=True)


@pytest.fixture(scope="module")
def loopback_head():
    if not can_unshare():
        pytest.skip("needs unprivileged `unshare` (user and PID namespaces) to stop only this test's head")
    head = LoopbackHead()
    yield head
    head.cleanup()
