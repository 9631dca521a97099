"""A Ray cluster of real nodes on this machine, for tests: each node in its own network namespace with
its own address (198.51.100.0/24, documentation addresses that exist only inside these namespaces),
its own temp directory (a private tmpfs on /tmp, in its own mount namespace) and its own PID namespace,
so that stopping or losing a node ends exactly its processes and no other Ray on this machine.

    head      198.51.100.1   (bridge br0; GCS 6379, dashboard and Jobs API 8265)
    node i    198.51.100.(i+1)
    client    198.51.100.10  (no Ray node: a machine outside the cluster that submits jobs)

Every namespace is linked to the head's bridge by a veth pair; none has a route anywhere else. Ray's
token authentication stays as Ray sets it (``~/.ray/auth_token``, which every namespace shares).
A node is lost as a machine is: its link goes down first (its heartbeats stop, nobody gets a reset),
then its processes die. Paths outside /tmp (``self.base``) are what every node shares; each node's own
/tmp is read from here through ``/proc/<its init>/root/tmp``.
"""

import os
import shutil
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NET = "198.51.100"
HEAD_IP, CLIENT_IP = f"{NET}.1", f"{NET}.10"
BIN = str(Path(sys.executable).parent)
# The head's GCS marks a silent node dead after its health checks fail: by Ray's defaults (a check every
# 3 s, each timing out after 10 s, 5 failures) about a minute after its link goes down. The same path in
# about 12 s (4 failed checks of 3 s), so that each lost-node test does not wait a minute for it; a
# healthy node would need 4 checks in a row slower than 3 s to be taken for lost.
FAST_HEALTH_CHECKS = {
    "RAY_health_check_period_ms": "2000",
    "RAY_health_check_timeout_ms": "3000",
    "RAY_health_check_failure_threshold": "4",
}
# what must stay visible inside a node's private /tmp: the Python environment and the checkout, where
# they lie under /tmp
KEEP = sorted({p for p in (Path(sys.prefix).resolve(), ROOT.resolve()) if Path("/tmp") in p.parents})


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = ["ip", *(["-n", ns] if ns else []), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    if done.returncode:
        raise RuntimeError(f"{' '.join(cmd)}: {done.stderr.strip()}")


def why_no_namespaces() -> str:
    """ "" where this process can make network, mount and PID namespaces, else why not."""
    if os.geteuid() != 0 or shutil.which("ip") is None or shutil.which("unshare") is None:
        return "needs root with `ip` (iproute2) and `unshare` to make network, mount and PID namespaces"
    probe = f"srprobe{uuid.uuid4().hex[:6]}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except RuntimeError as err:
        return f"cannot make a network namespace: {err}"
    return ""


class Node:
    def __init__(self, cluster: "NamespaceCluster", name: str, ip: str, command: str):
        self.name, self.ip, self.ns = name, ip, f"{cluster.tag}{name}"
        self.started = cluster.base / f"{name}.started"
        self.log = cluster.base / f"{name}.log"
        # the node's own empty /tmp, with the interpreter's environment and the checkout bound back in where
        # they live under /tmp (as CI's fresh venv does): every node runs the same code, as machines would
        host_tmp = cluster.base / f"{name}.host-tmp"
        keep = "".join(f" && mkdir -p {p} && mount --bind {host_tmp}/{p.relative_to('/tmp')} {p}" for p in KEEP)
        script = (
            f"mkdir -p {host_tmp} && mount --bind /tmp {host_tmp} && mount -t tmpfs tmpfs /tmp{keep} && "
            f"{command} > {self.log} 2>&1 && touch {self.started}; exec sleep infinity"
        )
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", self.ns, "unshare", "--mount", "--propagation", "private", "--pid", "--fork"]
            + ["--mount-proc", "bash", "-c", script],
            env=cluster.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    def init_pid(self) -> int:
        """PID 1 of the node's PID namespace, as this machine numbers it (its death ends the node)."""
        children = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split()
        return int(children[0])

    def tmp(self) -> Path:
        """The node's own /tmp, seen from here."""
        return Path(f"/proc/{self.init_pid()}/root/tmp")

    def wait_started(self, timeout: float = 180) -> None:
        deadline = time.monotonic() + timeout
        while not self.started.exists():
            log = self.log.read_text() if self.log.exists() else ""
            assert self.proc.poll() is None and time.monotonic() < deadline, f"{self.name} did not start:\n{log}"
            time.sleep(0.3)

    def lose(self) -> None:
        """As a machine is lost: the link goes down (no reset reaches anyone), then every process dies."""
        if self.proc.poll() is None:
            _ip("link", "set", "eth0", "down", ns=self.ns)
            os.kill(self.init_pid(), 9)
            self.proc.wait(timeout=60)


class NamespaceCluster:
    def __init__(self, workers: int = 1, head_cpus: int = 1, worker_cpus: int = 1):
        self.tag = f"sr{uuid.uuid4().hex[:5]}"
        self.base = Path(f"/var/tmp/{self.tag}")  # what every node sees (not under any node's /tmp)
        self.base.mkdir(parents=True)
        self.env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "PATH": f"{BIN}:{os.environ['PATH']}",
            "RAY_USAGE_STATS_ENABLED": "0",
            **FAST_HEALTH_CHECKS,
        }
        self.gcs = f"{HEAD_IP}:6379"
        self.dashboard = f"http://{HEAD_IP}:8265"
        self.nodes: list[Node] = []
        self._namespaces: list[str] = []
        try:
            self._start_all(workers, head_cpus, worker_cpus)
        except BaseException:
            self.stop()
            raise

    def _start_all(self, workers: int, head_cpus: int, worker_cpus: int) -> None:
        self._network(workers)
        self.head = self._start(
            "head",
            HEAD_IP,
            f"ray start --head --node-ip-address={HEAD_IP} --port=6379 --dashboard-host={HEAD_IP} "
            f"--num-cpus={head_cpus} --disable-usage-stats",
        )
        self.head.wait_started()
        self.workers = [
            self._start(
                f"n{i}",
                f"{NET}.{i + 1}",
                f"ray start --address={self.gcs} --node-ip-address={NET}.{i + 1} --num-cpus={worker_cpus} "
                "--disable-usage-stats",
            )
            for i in range(1, workers + 1)
        ]
        for w in self.workers:
            w.wait_started()
        self.wait_for_nodes(1 + workers)

    def wait_for_nodes(self, count: int, timeout: float = 120, ip: str = "") -> None:
        """Until the GCS holds ``count`` alive nodes (with ``ip``: among them one of that address)."""
        probe = (
            "import ray, sys, time; ray.init(address=sys.argv[1], log_to_driver=False); "
            "end = time.monotonic() + float(sys.argv[3]); "
            "live = lambda: [n['NodeManagerAddress'] for n in ray.nodes() if n['Alive']]; "
            "ok = lambda: len(live()) >= int(sys.argv[2]) and (not sys.argv[4] or sys.argv[4] in live()); "
            "[time.sleep(0.3) for _ in iter(lambda: ok() or time.monotonic() > end, True)]; "
            "sys.exit(0 if ok() else 1)"
        )
        done = self.run(
            "head", sys.executable, "-c", probe, self.gcs, str(count), str(timeout), ip, timeout=timeout + 60
        )
        assert done.returncode == 0, f"{count} nodes did not join: {done.stderr[-2000:]}"

    def watch_placement(self, node: Node) -> subprocess.Popen:
        """A driver on the head, connected once this returns, that exits 0 as soon as a placement group
        has a bundle reserved on ``node``: where Tune creates a trial, its resources are reserved so, and
        the trial's process is started in them next."""
        return self._watch(
            node,
            "from ray.util.placement_group import placement_group_table; "
            "placed = lambda: any(g['state'] == 'CREATED' and node in g['bundles_to_node_id'].values() "
            "for g in placement_group_table().values())",
        )

    def watch_actor(self, node: Node, class_name: str) -> subprocess.Popen:
        """A driver on the head, connected once this returns, that exits 0 as soon as an actor of
        ``class_name`` is placed on ``node``: from when its worker process is leased there (before its
        ``__init__`` runs) to its end. A poll of the node's processes can miss an actor that lives a
        second; the GCS holds its node from the lease on."""
        return self._watch(
            node,
            "placed = lambda: any(a['ActorClassName'] == sys.argv[3] and a['Address']['NodeID'] == node "
            "and a['State'] in ('PENDING_CREATION', 'ALIVE') for a in ray._private.state.actors().values())",
            class_name,
        )

    def _watch(self, node: Node, placed: str, *args: str) -> subprocess.Popen:
        """A driver on the head that exits 0 once ``placed()`` (Python defining it from ``node``, the
        node's id, and ``sys.argv[3:]``, ``args``) holds; returned once connected."""
        from helpers import wait_for

        probe = (
            "import ray, sys, time; ray.init(address=sys.argv[1], log_to_driver=False); "
            "node = next(n['NodeID'] for n in ray.nodes() if n['Alive'] and n['NodeManagerAddress'] == sys.argv[2]); "
            f"{placed}; print('watching', flush=True); "
            "[time.sleep(0.05) for _ in iter(placed, True)]"
        )
        log = self.base / f"watch-{node.name}.out"
        with log.open("w") as out:
            proc = self.popen("head", sys.executable, "-c", probe, self.gcs, node.ip, *args, stdout=out, stderr=out)
        wait_for(lambda: "watching" in log.read_text(), 120, proc, "the watcher", seen=log.read_text)
        return proc

    def _network(self, workers: int) -> None:
        head = f"{self.tag}head"
        _ip("netns", "add", head)
        self._namespaces.append(head)
        _ip("link", "set", "lo", "up", ns=head)
        _ip("link", "add", "br0", "type", "bridge", ns=head)
        _ip("addr", "add", f"{HEAD_IP}/24", "dev", "br0", ns=head)
        _ip("link", "set", "br0", "up", ns=head)
        for name, ip in [*((f"n{i}", f"{NET}.{i + 1}") for i in range(1, workers + 1)), ("client", CLIENT_IP)]:
            self._link(name, ip)

    def _link(self, name: str, ip: str) -> None:
        """A namespace ``name`` with address ``ip``, linked to the head's bridge by a veth pair."""
        i = len(self._namespaces)
        head, ns, outer, inner = f"{self.tag}head", f"{self.tag}{name}", f"{self.tag}v{i}", f"{self.tag}p{i}"
        _ip("netns", "add", ns)
        self._namespaces.append(ns)
        _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
        _ip("link", "set", outer, "netns", head)
        _ip("link", "set", inner, "netns", ns)
        _ip("link", "set", outer, "master", "br0", ns=head)
        _ip("link", "set", outer, "up", ns=head)
        _ip("link", "set", inner, "name", "eth0", ns=ns)
        _ip("addr", "add", f"{ip}/24", "dev", "eth0", ns=ns)
        _ip("link", "set", "eth0", "up", ns=ns)
        _ip("link", "set", "lo", "up", ns=ns)

    def add_worker(self, cpus: int = 1) -> Node:
        """One more worker node, joined (as a machine added to the cluster, e.g. after one was lost)."""
        index = len(self.workers) + 1
        name, ip = f"n{index}", f"{NET}.{index + 1}"
        self._link(name, ip)
        node = self._start(
            name,
            ip,
            f"ray start --address={self.gcs} --node-ip-address={ip} --num-cpus={cpus} --disable-usage-stats",
        )
        self.workers.append(node)
        node.wait_started()
        self.wait_for_nodes(2, ip=ip)
        return node

    def _start(self, name: str, ip: str, command: str) -> Node:
        node = Node(self, name, ip, command)
        self.nodes.append(node)
        return node

    def run(self, ns: str, *cmd: str, timeout: float = 600, cwd: Path = ROOT, env: dict | None = None, **kw):
        """A command in namespace ``ns`` ("client", or a node's name: then in its network and its mounts,
        so that it sees that node's own /tmp), and its PID namespace: a command on a node ends with it)."""
        node = next((n for n in self.nodes if n.name == ns), None)
        prefix = (
            ["nsenter", f"--target={node.init_pid()}", "--net", "--mount", "--pid", f"--wd={cwd}"]
            if node
            else ["ip", "netns", "exec", f"{self.tag}{ns}"]
        )
        return subprocess.run(
            [*prefix, *cmd],
            cwd=cwd,
            env={**self.env, **(env or {})},
            capture_output=True,
            text=True,
            timeout=timeout,
            **kw,
        )

    def popen(self, ns: str, *cmd: str, cwd: Path = ROOT, **kw) -> subprocess.Popen:
        node = next(n for n in self.nodes if n.name == ns)
        prefix = ["nsenter", f"--target={node.init_pid()}", "--net", "--mount", "--pid", f"--wd={cwd}"]
        return subprocess.Popen([*prefix, *cmd], cwd=cwd, env=self.env, **kw)

    def stop(self) -> None:
        """Ends exactly this cluster's processes (each node's PID namespace) and its namespaces."""
        for node in reversed(self.nodes):
            if node.proc.poll() is None:
                try:
                    os.kill(node.init_pid(), 9)
                except (OSError, IndexError, ValueError):
                    node.proc.kill()
                node.proc.wait(timeout=60)
        for ns in reversed(self._namespaces):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=60)
        shutil.rmtree(self.base, ignore_errors=True)


def ns_cluster_fixture(workers: int = 1, head_cpus: int = 1, worker_cpus: int = 1):
    """A module-scoped fixture: ``ns_cluster = ns_cluster_fixture(...)`` in a test module."""

    @pytest.fixture(scope="module")
    def fixture():
        why = why_no_namespaces()
        if why:
            pytest.skip(why)
        cluster = NamespaceCluster(workers, head_cpus, worker_cpus)
        try:
            yield cluster
        finally:
            cluster.stop()

    return fixture
