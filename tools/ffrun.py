"""Run FreeFEM scenes from Python (the tests, the studies) and read what they write.

run_scene("scenarios/verify/terzaghi.edp", "-nz", 10, defines={"dimension": 3}) runs
FreeFem++ -nw -ns -v 0 <scene> -Ddimension=3 -nz 10 -out <fresh folder> from the repository
root with the project's plugin and include paths, and returns a Run with the exit status,
the output, and the run's norms.tsv (if any) as a dict of numpy columns.
"""
import os
import re
import subprocess
import tempfile
from dataclasses import dataclass, field

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def freefem_env():
    """Environment of a FreeFEM run: the paths the Makefile exports, set if missing."""
    env = dict(os.environ)
    env.setdefault("FF_LOADPATH", os.path.join(ROOT, "build", "plugins") + ";/usr/lib/freefem++")
    env.setdefault("FF_INCLUDEPATH", "/usr/include/freefem++/idp")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    blas = "/usr/lib/x86_64-linux-gnu/openblas-pthread"
    if os.path.isdir(blas) and blas not in env.get("LD_LIBRARY_PATH", ""):
        env["LD_LIBRARY_PATH"] = blas + (":" + env["LD_LIBRARY_PATH"] if env.get("LD_LIBRARY_PATH") else "")
    return env


@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str
    out: str
    norms: dict = field(default_factory=dict)

    def file(self, name):
        with open(os.path.join(self.out, name)) as f:
            return f.read()

    def result(self, tag):
        """The 'key value' pairs of the last stdout line starting with tag, as floats."""
        lines = [l for l in self.stdout.splitlines() if l.startswith(tag)]
        assert lines, f"no line starting with {tag!r} in the output:\n{self.stdout[-3000:]}"
        words = lines[-1].split()[1:]
        return {k: float(v) for k, v in zip(words[::2], words[1::2])}


def read_norms(path):
    """norms.tsv -> {column name: numpy array}"""
    with open(path) as f:
        header = f.readline().split()
        rows = [list(map(float, line.split())) for line in f if line.strip()]
    data = np.array(rows).reshape(len(rows), len(header))
    return {name: data[:, k] for k, name in enumerate(header)}


def run_scene(scene, *args, defines=None, out=None, timeout=1800, check=True, np=1):
    """Run a scene (on np MPI ranks through tools/ff-mpirun.sh when np > 1); with check=True
    a non-zero exit status fails with the run's output."""
    if out is None:
        base = os.path.join(ROOT, "results", "test")
        os.makedirs(base, exist_ok=True)
        out = tempfile.mkdtemp(prefix=re.sub(r"\W", "-", os.path.basename(scene)) + "-", dir=base)
        os.rmdir(out)   # the run creates it (and must not, when its input is refused)
    cmd = ["FreeFem++", "-nw", "-ns", "-v", "0", scene] if np == 1 else ["tools/ff-mpirun.sh", str(np), scene]
    cmd += [f"-D{k}={v}" for k, v in (defines or {}).items()]
    cmd += [str(a) for a in args] + ["-out", out]
    proc = subprocess.run(cmd, cwd=ROOT, env=freefem_env(), capture_output=True, text=True, timeout=timeout)
    run = Run(proc.returncode, proc.stdout, proc.stderr, out)
    norms = os.path.join(out, "norms.tsv")
    if os.path.exists(norms):
        run.norms = read_norms(norms)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited with {proc.returncode}\n"
                             f"stdout:\n{proc.stdout[-4000:]}\nstderr:\n{proc.stderr[-2000:]}")
    return run


def observed_orders(h, err):
    """Convergence orders log(e_k/e_{k+1})/log(h_k/h_{k+1}) between successive meshes."""
    h, err = np.asarray(h, float), np.asarray(err, float)
    return np.log(err[:-1] / err[1:]) / np.log(h[:-1] / h[1:])
