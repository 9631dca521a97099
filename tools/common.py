"""What the developer tools in tools/ share: the checkout, the machine they ran on, timing, Ray, and
writing JSON + Markdown.

``tools`` is a package run from the repository root (``python -m tools.bench.bench_throughput``), so
that ``tools`` and ``sami_ray`` import from the checkout; no tool edits ``sys.path``. Each benchmark
writes its rows to ``results/bench/<name>.json`` and a Markdown table beside it.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results" / "bench"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    """Cores, CPU model, GPU (or None) and the versions a rate depends on."""
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return {
        "cores": os.cpu_count(),
        "cpu": cpu_model(),
        "gpu": gpu,
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def machine_line(m: dict) -> str:
    return f"{m['cores']} cores, {m['cpu']}" + (f", {m['gpu']}" if m.get("gpu") else ", no GPU")


def today() -> str:
    return datetime.date.today().isoformat()


class Timer:
    """Wall-clock and CPU seconds of a block: ``with Timer() as t: ...; t.wall, t.cpu``. ``cpu`` is this
    thread's CPU time (time spent descheduled on a shared machine does not count)."""

    def __init__(self, cpu_clock: Callable[[], float] = time.thread_time):
        self.cpu_clock, self.wall, self.cpu = cpu_clock, 0.0, 0.0

    def __enter__(self) -> Timer:
        self._t, self._c = time.perf_counter(), self.cpu_clock()
        return self

    def __exit__(self, *exc) -> None:
        self.wall, self.cpu = time.perf_counter() - self._t, self.cpu_clock() - self._c


def rate(count: float, seconds: float, digits: int = 3) -> float:
    return round(count / seconds, digits)


def start_ray(num_cpus: int | None = None, address: str = "") -> None:
    """The project's own Ray start (``sami_ray.runtime.driver.init_ray``): a new local Ray on this
    machine's cores, or the cluster at ``address``. Local workers inherit this process's environment
    (PYTHONPATH, SAMI_TASKS_DIR, THP_MEM_ALLOC_ENABLE); they must import this checkout's sami_ray."""
    import ray

    from sami_ray.config import load_config
    from sami_ray.runtime.driver import init_ray

    where = [f"runtime.address={address}"] if address else [f"runtime.num_cpus={num_cpus or os.cpu_count()}"]
    init_ray(load_config(None, where))
    found = ray.get(ray.remote(lambda: __import__("sami_ray").__file__).remote())
    print(f"sami_ray inside Ray workers: {found}", flush=True)
    assert found.startswith(str(ROOT)), f"Ray workers import sami_ray from {found}, not {ROOT}"


def emit(row: dict) -> dict:
    """Prints a row (without the bulky machine and notes) as one JSON line and returns it."""
    print(json.dumps({k: v for k, v in row.items() if k not in ("machine", "notes")}), flush=True)
    return row


def guarded(fn: Callable[..., dict], *args) -> list[dict]:
    """One measurement; a failing one is reported and skipped, not fatal to the whole benchmark."""
    try:
        return [emit(fn(*args))]
    except Exception as err:  # noqa: BLE001
        first = (str(err).splitlines() or [""])[0][:300]
        print(f"FAILED {fn.__name__}{args}: {type(err).__name__}: {first}", flush=True)
        return []


def markdown_table(header: list[str], align: str, rows: list[list]) -> list[str]:
    """Lines of a Markdown table; ``align`` has one letter per column: l (left) or r (right)."""
    rule = ["---:" if a == "r" else "---" for a in align]
    return ["| " + " | ".join(header) + " |", "|" + "|".join(rule) + "|"] + [
        "| " + " | ".join("" if v is None else str(v) for v in r) + " |" for r in rows
    ]


def write_results(out: Path, data, markdown: list[str]) -> None:
    """``out`` (JSON) and ``out`` with suffix .md, the directory made if needed."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1) + "\n")
    out.with_suffix(".md").write_text("\n".join(markdown) + "\n")
