"""sami_ray.stopping on real signals, in a child process of its own: the first signal interrupts,
later ones wait for the clean-up, a deferred phase gets the signal instead, and an exit code once
decided stands against a late SIGTERM."""

import signal
import subprocess
import sys
import textwrap

import pytest

CHILD = textwrap.dedent("""
    import os, signal, sys, time
    from sami_ray import stopping

    stopping.install()
    mode = sys.argv[1]
    try:
        if mode == "deferred":
            stopped = []
            with stopping.deferred_to(lambda: stopped.append(True)):
                print("ready", flush=True)
                while not stopped:
                    time.sleep(0.01)
            print("deferred stop", flush=True)
        else:
            print("ready", flush=True)
            while True:
                time.sleep(0.01)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        if mode == "cleanup":  # a second signal during the clean-up is recorded, not raised
            print("cleaning", flush=True)
            while len(stopping._received) < 2:
                time.sleep(0.01)
            print("clean-up done", flush=True)
    print("requested", stopping.requested(), flush=True)
    if mode == "late":  # the exit code is decided; a SIGTERM after it must not turn into a kill
        stopping.quiet_exit()
        if callable(signal.getsignal(signal.SIGTERM)):  # what Python's own shutdown does next
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
        print("exiting", flush=True)
        sys.stdin.readline()
        sys.exit(7)
    sys.exit(stopping.EXIT_CODE if stopping.requested() else 0)
""")


def _child(mode: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, mode], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "ready"
    return proc


def _lines_until(proc: subprocess.Popen, last: str) -> list[str]:
    lines = []
    while not lines or lines[-1] != last:
        line = proc.stdout.readline()
        assert line, f"the child ended after {lines} before printing {last!r}"
        lines.append(line.strip())
    return lines


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_the_first_signal_interrupts_and_the_command_exits_130(sig):
    proc = _child("plain")
    proc.send_signal(sig)
    assert proc.communicate(timeout=60)[0].split() == ["interrupted", "requested", "True"]
    assert proc.returncode == 130


def test_a_second_signal_does_not_interrupt_the_clean_up():
    proc = _child("cleanup")
    proc.send_signal(signal.SIGTERM)
    assert _lines_until(proc, "cleaning") == ["interrupted", "cleaning"]
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert out.split() == ["clean-up", "done", "requested", "True"] and proc.returncode == 130


def test_a_deferred_phase_takes_the_signal_instead_of_an_interrupt():
    proc = _child("deferred")
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert out.split() == ["deferred", "stop", "requested", "True"] and proc.returncode == 130


def test_a_signal_after_the_exit_code_is_decided_leaves_it_standing():
    proc = _child("late")
    proc.send_signal(signal.SIGTERM)  # a first stop: interrupted, then the exit code is decided
    assert _lines_until(proc, "exiting")[-3:] == ["interrupted", "requested True", "exiting"]
    proc.send_signal(signal.SIGTERM)  # now ignored: without quiet_exit this would end the child with -15
    proc.stdin.write("\n")
    proc.stdin.flush()
    proc.communicate(timeout=60)
    assert proc.returncode == 7


SWALLOWED = textwrap.dedent("""
    import os, signal, sys, time, weakref
    from sami_ray import stopping

    def rays_handler(signum, frame):  # what a Ray worker's SIGTERM handler does
        raise SystemExit(1)

    if sys.argv[1] == "command":  # a command's own stop: its first signal must not be lost either
        stopping.install()
    else:
        signal.signal(signal.SIGTERM, rays_handler)
    if sys.argv[1] == "hooked":
        stopping.guard_swallowed_stops()

    class Thing:
        pass

    def callback(_ref):  # the signal lands while a weakref callback runs, whose exceptions Python swallows
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(100_000):
            pass

    try:
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing
        # a command's long phase: a lost stop would leave it running to its end
        give_up = time.monotonic() + (60 if sys.argv[1] == "command" else 0)
        while time.monotonic() < give_up:
            time.sleep(0.01)
        print("lived on", flush=True)
    except KeyboardInterrupt:
        print("stopped", flush=True)
        sys.exit(stopping.EXIT_CODE)
""")


@pytest.mark.parametrize("mode", ["plain", "hooked", "command"])
def test_a_stop_that_python_would_swallow_still_stops_without_a_traceback(mode):
    """A Ray worker's SystemExit ends the process; a command's first stop is raised again, in its code."""
    done = subprocess.run([sys.executable, "-c", SWALLOWED, mode], capture_output=True, text=True, timeout=120)
    if mode == "plain":  # the failure it prevents: a printed traceback and a process that lives on
        assert "Traceback" in done.stderr and "lived on" in done.stdout and done.returncode == 0
    elif mode == "hooked":
        assert (done.returncode, done.stdout, done.stderr) == (1, "", "")
    else:
        assert (done.returncode, done.stdout, done.stderr) == (130, "stopped\n", "")


BUSY_RAY = textwrap.dedent("""
    import glob, os, signal, sys, time
    import psutil, ray
    from sami_ray.runtime.driver import shutdown_ray

    class Slow:
        def __del__(self):
            time.sleep(1.0)   # where Python swallows an exception: a signal landing here is printed

    @ray.remote(num_cpus=0)
    class Busy:
        def spin(self, marker):
            with open(marker + ".tmp", "w") as f:
                f.write(str(os.getpid()))
            os.rename(marker + ".tmp", marker)
            while True:
                Slow()   # its finalizer runs at once: the actor is nearly always inside one

    if sys.argv[1] == "guarded":   # the local Ray of a sami-ray command
        from sami_ray.config import load_config
        from sami_ray.runtime.driver import init_ray
        init_ray(load_config(None, ["runtime.num_cpus=1"]))
    else:
        ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    session = ray._private.worker._global_node.get_session_dir_path()
    print(session, flush=True)
    Busy.remote().spin.remote(sys.argv[2])
    while not os.path.exists(sys.argv[2]):
        time.sleep(0.05)
    if sys.argv[1] in ("plain", "guarded"):
        # the SIGTERM that Ray sends a worker it ends (at shutdown, or a trial's Tune stops), sent here so
        # that it reaches the worker before the raylet goes (which would end the worker another way); wait
        # for what the worker prints, or for its end
        pid = int(open(sys.argv[2]).read())
        os.kill(pid, signal.SIGTERM)
        give_up = time.monotonic() + 120
        logs = os.path.join(session, "logs", "worker-*.err")
        while time.monotonic() < give_up and psutil.pid_exists(pid) and not any(
                "SystemExit" in open(p).read() for p in glob.glob(logs)):
            time.sleep(0.05)
        print("worker", "ended" if not psutil.pid_exists(pid) else "lives", flush=True)
    shutdown_ray(after_a_stop=sys.argv[1] == "stop")
""")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("mode", ["plain", "stop", "guarded"])
def test_after_a_stop_the_local_ray_ends_without_a_worker_traceback(mode, tmp_path):
    """Ray's shutdown ends its workers with SIGTERM, whose handler raises SystemExit wherever a worker is:
    inside a finalizer Python prints it ("Exception ignored ... Traceback", which a sweep's output showed
    when a stop caught a trial still importing; "plain" shows it with that SIGTERM sent directly). After a
    stop the workers are killed first; and a worker of a command's local Ray that gets that SIGTERM anyway
    (a trial Tune ends, before the trial's code has run) ends at once, printing nothing."""
    from pathlib import Path

    done = subprocess.run(
        [sys.executable, "-c", BUSY_RAY, mode, str(tmp_path / "busy")], capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 0 and (tmp_path / "busy").exists(), done.stderr[-3000:]
    logs = "".join(p.read_text() for p in (Path(done.stdout.splitlines()[0]) / "logs").glob("worker-*.err"))
    if mode == "plain":  # the failure it prevents
        assert "Exception ignored" in logs and "SystemExit" in logs, logs[-3000:]
    else:
        assert "Traceback" not in logs, logs[-3000:]
    if mode == "guarded":
        assert "worker ended" in done.stdout.splitlines(), done.stdout[-3000:]
