"""Killing a run after a checkpoint and comparing the resumed run's logs with the whole run's
(tests/test_first_step.py, tests/test_time_scheme.py)."""
import os
import signal
import time


def checkpoint_step(out):
    """The step of out's checkpoint, -1 when there is none (yet)."""
    try:
        with open(os.path.join(out, "checkpoint.txt")) as f:
            return int(f.readline().split()[1])
    except (OSError, IndexError, ValueError):
        return -1


def kill_after_checkpoint(proc, out, step, timeout=600):
    """SIGKILL proc once out holds a checkpoint of at least step; returns the step it holds."""
    deadline = time.time() + timeout
    while checkpoint_step(out) < step:
        assert proc.poll() is None and time.time() < deadline, f"the run ended or stalled before step {step}"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    return checkpoint_step(out)


def assert_same_logs(whole, resumed, names=("norms.tsv", "steps.tsv", "newton.tsv")):
    """The logs of the two runs line by line (steps.tsv without its wall-clock column)."""
    for name in names:
        with open(os.path.join(whole, name)) as a, open(os.path.join(resumed, name)) as b:
            lines_a, lines_b = a.read().splitlines(), b.read().splitlines()
        if name == "steps.tsv":
            lines_a = ["\t".join(l.split("\t")[:7] + l.split("\t")[8:]) for l in lines_a]
            lines_b = ["\t".join(l.split("\t")[:7] + l.split("\t")[8:]) for l in lines_b]
        assert lines_a == lines_b, name
