"""Before a sweep or search on a cluster of several nodes starts any trial: the experiment's lasting
place (``log.storage``, else the experiment directory under ``log.root``) must be one that every node
sees. The driver writes a marker there; a tiny task on each node reads it back. A node that reads
something else (its own disk, an empty temp directory) makes the sweep a one-line error naming
``log.storage``, exit 2, before Tune starts: otherwise its trials fail with Tune's "Unable to set up
cluster storage", or write results where nobody finds them.
"""

from __future__ import annotations

import logging
import uuid

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from sami_ray.config import ConfigError
from sami_ray.runtime.result_storage import filesystem, write_bytes

log = logging.getLogger("sami_ray")
MARKER = ".sami-ray-shared-{token}"
CHECK_TIMEOUT_S = 120.0  # a node that gives no answer by then is not waited for (Ray will find it lost)


@ray.remote(num_cpus=0, max_retries=0)
def _reads_marker(where: str, token: str) -> str:
    """On one node: "" where it reads the driver's marker at ``where``, else what it found instead."""
    try:
        fs, path = filesystem(where)
        with fs.open_input_stream(f"{path}/{MARKER.format(token=token)}") as f:
            seen = f.readall().decode()
    except Exception as err:  # noqa: BLE001 - any failure to read it is the answer
        return f"{type(err).__name__}: {(str(err).splitlines() or [''])[0]}"
    return "" if seen == token else f"another marker ({seen!r})"


def _answers(where: str, token: str, nodes: list[dict]) -> dict[str, str]:
    """Node address -> "" or why it does not see ``where``; nodes that are lost or silent are left out."""
    refs = {
        _reads_marker.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote(
            where, token
        ): n["NodeManagerAddress"]
        for n in nodes
    }
    ready, silent = ray.wait(list(refs), num_returns=len(refs), timeout=CHECK_TIMEOUT_S)
    answers = {}
    for ref in ready:
        try:
            answers[refs[ref]] = ray.get(ref)
        except ray.exceptions.RayError as err:  # the node went while it answered
            log.warning("storage check: node %s lost (%s)", refs[ref], type(err).__name__)
    for ref in silent:
        log.warning("storage check: node %s gave no answer in %.0f s", refs[ref], CHECK_TIMEOUT_S)
    return answers


def check_shared_storage(where: str, storage: str) -> None:
    """Refuses, with one line naming ``log.storage``, a place not every alive node sees (several nodes only)."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    if len(nodes) < 2:
        return
    fs, path = filesystem(where)
    token = uuid.uuid4().hex
    fs.create_dir(path, recursive=True)
    marker = f"{path}/{MARKER.format(token=token)}"
    write_bytes(fs, marker, token.encode())
    try:
        blind = {node: why for node, why in _answers(where, token, nodes).items() if why}
    finally:
        fs.delete_file(marker)
    if blind:
        node, why = sorted(blind.items())[0]
        shown = (
            f"log.storage={storage!r}" if storage else f"log.storage is not set, and the experiment directory {where}"
        )
        raise ConfigError(
            f"{shown} is not visible from node {node} ({len(blind)} of {len(nodes)} nodes; {why}): give log.storage "
            f"a place every node shares (an absolute path on a shared volume, or s3://, gs://)"
        )
