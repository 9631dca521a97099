"""Continuing an experiment (the same `sami-ray sweep` or `tune` command again): the restored state must be
the one this command asks for.

On its first start an experiment records, beside Tune's state, what it runs: a digest of the trials'
base configs (every section but ``log`` and ``runtime``, which say where and how, not what) and, for a
grid, its trials' field values. A rerun compares that record and Tune's restored trials with the command
it is given, before Ray starts:

- the same config and grid: Tune restores the experiment (finished trials stay, others resume); a grid
  run a few trials at a time may have had only some of its trials created: Tune's restored variant
  generator creates the rest;
- a saved state with no trial, or in which no trial ever started (the first attempt died while Tune
  created its first trial): nothing is lost by starting afresh, so Tune's state is set aside and the grid starts anew;
- anything else (another grid, another config): a one-line error naming the experiment directory and
  how to start afresh, exit 2, nothing changed.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import logging
import os

from sami_ray.config import ConfigError
from sami_ray.runtime.result_storage import filesystem, write_bytes

log = logging.getLogger("sami_ray")
RECORD_FILE = "sami-ray-experiment.json"
STATE_FILE = "experiment_state-*.json"
GENERATOR_STATE = "basic-variant-state-*.json"
TUNE_STATE = (STATE_FILE, GENERATOR_STATE, "search_gen_state-*.json", "searcher-state-*.pkl", "tuner.pkl")


def _canonical(fields: dict) -> str:
    return json.dumps(fields, sort_keys=True, default=str)


def experiment_record(bases: dict, axes: list[str], trials: list[dict] | None) -> dict:
    """What an experiment runs: a digest of its base configs without ``log`` and ``runtime``, its swept
    fields and, for a grid, every trial's field values (None for a search: Tune samples them)."""
    what = {key: {k: v for k, v in base.items() if k not in ("log", "runtime")} for key, base in bases.items()}
    return {
        "config_digest": hashlib.sha256(_canonical(what).encode()).hexdigest(),
        "fields": sorted(axes),
        "trials": None if trials is None else sorted(_canonical({k: t[k] for k in axes}) for t in trials),
    }


def _files(experiment: str) -> tuple:
    import pyarrow.fs

    fs, path = filesystem(experiment)
    infos = fs.get_file_info(pyarrow.fs.FileSelector(path, allow_not_found=True))
    return fs, path, [i for i in infos if i.type == pyarrow.fs.FileType.File]


def _read_json(fs, path: str):
    with fs.open_input_stream(path) as f:
        return json.loads(f.readall())


def write_record(experiment: str, record: dict) -> None:
    fs, path = filesystem(experiment)
    fs.create_dir(path, recursive=True)
    write_bytes(fs, f"{path}/{RECORD_FILE}", json.dumps(record, indent=1).encode())


def restored_trials(experiment: str) -> list[tuple[dict, bool]]:
    """(field values, whether it ever started) of each trial in Tune's newest saved state."""
    fs, _, files = _files(experiment)
    states = sorted((i for i in files if fnmatch.fnmatch(i.base_name, STATE_FILE)), key=lambda i: i.base_name)
    if not states:
        return []
    trials = []
    for trial_json, meta_json in _read_json(fs, states[-1].path)["trial_data"]:
        trial, meta = json.loads(trial_json), json.loads(meta_json)
        started = trial.get("status") != "PENDING" or meta.get("last_result") not in (None, "{}", "None")
        trials.append((trial.get("config") or {}, started))
    return trials


def _set_aside(experiment: str) -> None:
    """Tune's state files moved out of the way (kept under ``.abandoned/``): the experiment starts anew."""
    fs, path, files = _files(experiment)
    fs.create_dir(f"{path}/.abandoned", recursive=True)
    for info in files:
        if any(fnmatch.fnmatch(info.base_name, p) for p in TUNE_STATE):
            fs.move(info.path, f"{path}/.abandoned/{os.path.basename(info.path)}")


def _mismatch(record: dict, stored: dict | None, trials: list[tuple[dict, bool]], generator_saved: bool) -> str:
    """Why the restored state is not the experiment the command asks for, or "". ``generator_saved``: Tune
    saved its variant generator, which goes on creating a grid's trials where it stopped."""
    if stored is not None and stored.get("config_digest") != record["config_digest"]:
        return "it was started with another config (the base config, --set or the grid file's set: differ)"
    restored = sorted(_canonical(fields) for fields, _ in trials)
    if any(set(json.loads(t)) - set(record["fields"]) for t in restored):
        return f"its trials sweep other fields than {', '.join(record['fields'])}"
    if record["trials"] is None or restored == record["trials"]:
        return ""
    foreign = sorted(set(restored) - set(record["trials"]))
    if not foreign and generator_saved and stored is not None and stored.get("trials") == record["trials"]:
        # a grid run a few trials at a time: Tune had created only some when it stopped, and its restored
        # variant generator, made from this very grid, creates the rest
        return ""
    other = foreign or sorted(set(record["trials"]) - set(restored))
    return f"its trials are another grid's ({len(restored)} restored, {len(record['trials'])} in the grid; e.g. {other[0]})"


def check_continuation(experiment: str, record: dict, shown: str) -> None:
    """Before Ray starts: lets a matching experiment be restored, sets aside a state in which no trial
    ever started, and refuses anything else with one line naming ``shown`` (the experiment directory)."""
    fs, path, files = _files(experiment)
    if not any(fnmatch.fnmatch(i.base_name, STATE_FILE) for i in files):
        if any(fnmatch.fnmatch(i.base_name, p) for i in files for p in TUNE_STATE):
            # Tune's tuner.pkl alone: the attempt died before Tune saved any trial
            log.info("%s: the saved experiment has no trial: starting afresh", shown)
            _set_aside(experiment)
        return
    stored = _read_json(fs, f"{path}/{RECORD_FILE}") if any(i.base_name == RECORD_FILE for i in files) else None
    trials = restored_trials(experiment)
    generator_saved = any(fnmatch.fnmatch(i.base_name, GENERATOR_STATE) for i in files)
    why = _mismatch(record, stored, trials, generator_saved)
    if not why:
        return
    if not any(started for _, started in trials):
        log.info("%s: no trial of the saved experiment had started (%s): starting afresh", shown, why)
        _set_aside(experiment)
        return
    raise ConfigError(
        f"experiment {shown} cannot be continued with this command: {why}; run it with its own grid and "
        f"config, or start afresh with another --name (or after deleting {shown})"
    )
