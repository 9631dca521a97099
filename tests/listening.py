"""What Ray's processes listen on, and what docs/clusters.md says they listen on (the table between the
``listening`` markers): each process role with the scopes it binds in local mode and with the documented
head command. Scopes: ``loopback`` (127.0.0.1, ::1), ``host`` (one of this machine's own addresses),
``all`` (0.0.0.0 or ::); ``—`` means it does not run or does not listen."""

import ipaddress
import re
from pathlib import Path

import psutil

README = Path(__file__).resolve().parents[1] / "docs" / "clusters.md"
MODES = ("local mode", "head command")


def readme_statement() -> dict[str, dict[str, set[str]]]:
    """role -> mode -> allowed scopes, parsed from docs/clusters.md."""
    text = README.read_text()
    table = text.split("<!-- listening:start -->")[1].split("<!-- listening:end -->")[0]
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in table.splitlines()
        if line.startswith("|") and not line.startswith("|---")
    ]
    header, body = rows[0], rows[1:]
    cols = {m: header.index(m) for m in MODES}
    out = {}
    for row in body:
        role = re.sub(r"[`*]", "", row[0])
        out[role] = {m: set() if row[cols[m]] == "—" else {s.strip() for s in row[cols[m]].split(",")} for m in MODES}
    return out


def scope(ip: str) -> str:
    addr = ipaddress.ip_address(ip)
    if getattr(addr, "ipv4_mapped", None):
        addr = addr.ipv4_mapped
    if addr.is_unspecified:
        return "all"
    return "loopback" if addr.is_loopback else "host"


def role(proc: psutil.Process, port: int, dashboard_port: int | None) -> str:
    name, cmd = proc.name(), " ".join(proc.cmdline())
    if name in ("gcs_server", "raylet"):
        return name
    if "dashboard/dashboard.py" in cmd:
        return "dashboard" if port == dashboard_port else "dashboard metrics"
    if "ray::DashboardAgent" in cmd or "dashboard/agent.py" in cmd:
        return "dashboard agent"
    if "ray::RuntimeEnvAgent" in cmd or "runtime_env/agent" in cmd:
        return "runtime-env agent"
    if "autoscaler/_private/monitor.py" in cmd:
        return "autoscaler monitor"
    if "ray.util.client.server" in cmd:
        return "Ray Client server"
    return "drivers, workers and actors"


def listening(pids: set[int], dashboard_port: int | None = None) -> set[tuple[str, str]]:
    """(role, scope) of every listening TCP socket of the given processes."""
    seen = set()
    for conn in psutil.net_connections(kind="tcp"):
        if conn.status == psutil.CONN_LISTEN and conn.pid in pids:
            try:
                seen.add((role(psutil.Process(conn.pid), conn.laddr.port, dashboard_port), scope(conn.laddr.ip)))
            except psutil.NoSuchProcess:
                pass
    return seen


def check_against_readme(seen: set[tuple[str, str]], mode: str) -> list[str]:
    """What listens beyond what docs/clusters.md states (empty when it is right)."""
    stated = readme_statement()
    return [f"{r} listens on {s} ({mode})" for r, s in sorted(seen) if r not in stated or s not in stated[r][mode]]
