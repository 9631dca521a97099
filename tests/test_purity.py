"""The maths never imports Ray: only sami_ray.runtime may. And the package's modules form layers: no
import circle, and no module imports one from a higher layer (LAYERS below)."""

import ast
import subprocess
import sys
from pathlib import Path

PURE = [
    "sami_ray.config_choices",
    "sami_ray.config",
    "sami_ray.preflight",
    "sami_ray.tasks",
    "sami_ray.models",
    "sami_ray.losses.sac",
    "sami_ray.losses.contrastive",
    "sami_ray.algo.learner",
    "sami_ray.algo.policy",
    "sami_ray.algo.rollout",
    "sami_ray.algo.task_envs",
    "sami_ray.replay",
    "sami_ray.eval.evaluate",
    "sami_ray.eval.targets",
    "sami_ray.eval.runs",
    "sami_ray.eval.store",
    "sami_ray.eval.stats",
    "sami_ray.eval.protocol",
    "sami_ray.eval.collect",
    "sami_ray.eval.report",
    "sami_ray.eval.figures",
    "sami_ray.eval.plots",
    "sami_ray.eval.render",
    "sami_ray.eval.report_cli",
    "sami_ray.agent",
    "sami_ray.export.onnx_file",
    "sami_ray.export.minari_dataset",
    "sami_ray.export.commands",
    "sami_ray.checkpoint",
    "sami_ray.rundir",
    "sami_ray.command_output",
    "sami_ray.replay.durable_replay",
    "sami_ray.runtime.schedule",
    "sami_ray.runtime.reporter",
    "sami_ray.runtime.dispatch",
    "sami_ray.runtime.actor_logic",
    "sami_ray.runtime.session",
    "sami_ray.runtime.local",
    "sami_ray.runtime.jobs",
    "sami_ray.reproduce.command",
    "sami_ray.reproduce.verdicts",
]


def test_pure_modules_import_without_ray():
    code = "import sys; sys.modules['ray'] = None\n" + "\n".join(f"import {m}" for m in PURE)
    subprocess.run([sys.executable, "-c", code], check=True)


def test_no_ray_import_outside_runtime():
    root = Path(__file__).resolve().parents[1] / "sami_ray"
    ray_free = {"schedule.py", "reporter.py", "dispatch.py", "actor_logic.py", "session.py", "local.py"}
    offenders = [
        str(p)
        for p in root.rglob("*.py")
        if ("runtime" not in p.parts or p.name in ray_free)
        and any(line.strip().startswith(("import ray", "from ray")) for line in p.read_text().splitlines())
    ]
    assert offenders == []


# The package's rooms, lowest first. A module may import from its own room or a lower one, never a higher
# one; the order is the one the code has (each room's imports, including those inside functions):
#   base      ranges, types, fieldspec (what a config field allows), config_choices (names of samplers and loss
#             forms, below both the config and their implementations), metrics, inputs (the encoder's
#             input rows, built alike by the policy and the replay): import nothing else
#   tasks     the task families, features and task sets; the package itself registers them. They take
#             plain values and never a Config, so the config may ask them which families exist
#   config    the typed config and the presets (each family's configs as data): imports only the two rooms below
#   parts     models, losses, the replay: built from a Config and the types
#   algo      learner, policy, rollout, env specs: assembled from the parts
#   run       checkpoint, run directory, preflight (the checks before a run: they build an env and a
#             learner, read checkpoints and probe the run directory)
#   eval      zero-shot evaluation and reports over run directories and checkpoints
#   takeaway  a trained agent outside the runtime (it acts as the evaluation acts), its ONNX file and the
#             run's replay log as a dataset
#   runtime   sessions, the Ray driver, Tune trials and sweeps: the one caller of preflight for a trial
#   reproduce a claim of the paper tested through the project's commands (sweep, eval, report)
#   cli       the command line: the one caller of preflight for train, --resume and --dry-run
LAYERS = [
    (
        "base",
        [
            "sami_ray.ranges",
            "sami_ray.types",
            "sami_ray.fieldspec",
            "sami_ray.config_choices",
            "sami_ray.metrics",
            "sami_ray.inputs",
            "sami_ray.provenance",
        ],
    ),
    ("tasks", ["sami_ray", "sami_ray.tasks"]),
    ("config", ["sami_ray.config", "sami_ray.presets"]),
    ("parts", ["sami_ray.models", "sami_ray.losses", "sami_ray.replay"]),
    ("algo", ["sami_ray.algo"]),
    ("run", ["sami_ray.checkpoint", "sami_ray.rundir", "sami_ray.preflight"]),
    ("eval", ["sami_ray.eval"]),
    ("takeaway", ["sami_ray.agent", "sami_ray.export"]),
    ("runtime", ["sami_ray.runtime"]),
    ("reproduce", ["sami_ray.reproduce"]),
    ("cli", ["sami_ray.cli"]),
]


# The one import that climbs, on purpose: ``sami_ray.load_agent`` is the package's front door, while the
# agent sits in the takeaway room (it builds a policy and reads checkpoints). The package imports it lazily,
# in a module-level ``__getattr__``, at the first use of the name, so ``import sami_ray`` (which every
# process does to register the task families) loads none of the layers above it, and the import graph still
# has no cycle. test_the_package_imports_the_agent_only_at_first_use checks both halves.
LAZY_CLIMBS = {("sami_ray", "sami_ray.agent")}


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(node: ast.AST, package: str) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    base = node.module or ""
    if node.level:  # relative: from the package, less one level per extra dot
        anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
        base = ".".join(anchor + ([base] if base else []))
    return [base] + [f"{base}.{alias.name}" for alias in node.names]  # `from pkg import module` too


def _import_graph() -> dict[str, set[str]]:
    """module -> the package's modules it imports anywhere in its source (top level or in functions)."""
    root = Path(__file__).resolve().parents[1] / "sami_ray"
    files = {_module_name(p, root): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        graph[name] = {
            target
            for node in ast.walk(ast.parse(path.read_text()))
            for target in _imported(node, package)
            if target in files and target != name
        }
    return graph


def _layer(module: str) -> int:
    """The room of a module: the longest prefix named in LAYERS."""
    matches = [
        (len(prefix), i)
        for i, (_, prefixes) in enumerate(LAYERS)
        for prefix in prefixes
        if module == prefix or module.startswith(prefix + ".")
    ]
    assert matches, f"{module} is in no layer of LAYERS: place it there"
    return max(matches)[1]


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle as [a, b, ..., a], or [] when there is none (depth-first search)."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(module: str) -> list[str]:
        state[module] = "open"
        stack.append(module)
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                return stack[stack.index(target) :] + [target]
            if target not in state and (found := visit(target)):
                return found
        state[module] = "done"
        stack.pop()
        return []

    return next((found for module in sorted(graph) if module not in state and (found := visit(module))), [])


def test_the_import_graph_sees_imports_inside_functions():
    graph = _import_graph()
    assert "sami_ray.runtime.driver" in graph["sami_ray.cli"]  # imported inside _start_run only
    assert {"sami_ray.algo.learner", "sami_ray.checkpoint"} <= graph["sami_ray.preflight"]


def test_no_import_cycle_between_modules():
    cycle = _cycle(_import_graph())
    assert cycle == [], " -> ".join(cycle)


def test_no_module_imports_from_a_higher_layer():
    graph = _import_graph()
    climbs = sorted(
        f"{m} ({LAYERS[_layer(m)][0]}) imports {t} ({LAYERS[_layer(t)][0]})"
        for m, targets in graph.items()
        for t in targets
        if _layer(t) > _layer(m) and (m, t) not in LAZY_CLIMBS
    )
    assert climbs == [], "\n".join(climbs)


def test_the_package_imports_the_agent_only_at_first_use():
    init = Path(__file__).resolve().parents[1] / "sami_ray" / "__init__.py"
    top_level = {t for node in ast.parse(init.read_text()).body for t in _imported(node, "sami_ray")}
    assert "sami_ray.agent" not in top_level  # only inside __getattr__
    code = (
        "import sys, sami_ray\n"
        "assert 'sami_ray.agent' not in sys.modules and 'sami_ray.algo.policy' not in sys.modules\n"
        "from sami_ray import load_agent\n"
        "assert load_agent is sys.modules['sami_ray.agent'].load_agent\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
