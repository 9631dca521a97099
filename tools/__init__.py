"""The project's developer tools, never needed to use sami-ray: benchmarks in ``tools.bench``, other
development scripts in ``tools.dev``, what they share in ``tools.common``. Run from the repository root
as modules, e.g. ``python -m tools.bench.bench_throughput --quick`` (tools/README.md)."""
