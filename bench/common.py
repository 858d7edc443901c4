"""Shared pieces of the benchmarks: timing, case results, machine facts, test data, caches.

Timing rule: the machine is shared and noisy, so every figure that enters a ratio is the
minimum over repeats (the least disturbed run), and both sides of a ratio are measured in the
same process and the same run.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinetosis_ros.cli.output import to_jsonable
from kinetosis_ros.contract import STANDARD_GRAVITY_MPS2


# ---------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------
def time_min(fn, repeats, min_total_s=0.0):
    """Minimum wall time of ``fn()`` over ``repeats`` calls (more while under ``min_total_s``).

    Returns ``(min_s, all_s, last_result)``.
    """
    times, result = [], None
    start = time.perf_counter()
    while len(times) < repeats or (time.perf_counter() - start) < min_total_s:
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 50:
            break
    return min(times), times, result


def log(message):
    """Progress line on stderr (stdout stays clean for --json)."""
    print(f"[bench] {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# Case results
# ---------------------------------------------------------------------------------------------
@dataclass
class Check:
    """One pass/fail condition of a case: what, measured value, limit, and whether it holds."""

    what: str
    value: float
    limit: str
    ok: bool


def case_result(name, ours_s, baseline_s, ratio, target, checks, **extra):
    """The JSON record of a case: ``met`` is true only if every check holds.

    ``reason`` lists the failing checks (empty when met); ``checks`` keeps all of them.
    """
    failing = [c for c in checks if not c.ok]
    record = {
        "name": name,
        "ours_s": _num(ours_s),
        "baseline_s": _num(baseline_s),
        "ratio": _num(ratio),
        "target": target,
        "met": not failing and bool(checks),
        "reason": "; ".join(f"{c.what} = {_fmt(c.value)} (needs {c.limit})" for c in failing)
        if failing else ("" if checks else "no checks ran"),
        "checks": [{"what": c.what, "value": _num(c.value), "limit": c.limit, "ok": bool(c.ok)}
                   for c in checks],
    }
    record.update({k: to_jsonable(v) for k, v in extra.items()})
    return record


def failed_case(name, target, error):
    """Record for a case that could not run (exception): met false, the error as reason."""
    return {"name": name, "ours_s": None, "baseline_s": None, "ratio": 0.0, "target": target,
            "met": False, "reason": f"case failed to run: {error}", "checks": []}


def _num(value):
    if value is None:
        return None
    value = float(value)
    return value if np.isfinite(value) else None


def _fmt(value):
    if value is None:
        return "n/a"
    value = float(value)
    if value == 0 or 1e-3 <= abs(value) < 1e5:
        return f"{value:.4g}"
    return f"{value:.3e}"


# ---------------------------------------------------------------------------------------------
# Machine
# ---------------------------------------------------------------------------------------------
def cpu_ticks():
    """``(steal, total)`` clock ticks of all CPUs since boot (``/proc/stat``), or None where
    the kernel does not say.  Steal is the time a virtual machine's CPUs were ready to run but
    the host ran something else: on a shared VM it is what makes one run slower than the next."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    ticks = [int(v) for v in fields[1:9]]   # user nice system idle iowait irq softirq steal
    return ticks[7], sum(ticks)


def steal_percent(before, after):
    """Share of the CPU time between two :func:`cpu_ticks` readings that the host stole, %."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return round(100.0 * (after[0] - before[0]) / (after[1] - before[1]), 1)


PROBE_ADDITIONS = 200_000
"""Length of :func:`speed_probe_ms`'s loop: 5.5 ms a pass on this VM (2026-12-17, 23:30)."""


def speed_probe_ms(repeats=5):
    """The fastest of ``repeats`` passes of a fixed pure-Python loop, ms: how fast the machine
    is right now.  On a shared VM that speed changes from one minute to the next with no CPU
    steal to show for it (a loop of 3 M additions: 0.20-0.34 s in five runs two seconds apart,
    2026-12-17), and the cases with an absolute target (the live tail's 0.5 ms) or a fixed
    cost inside a ratio (Dask's start-up) follow it; the bench reads it before and after every
    case, so that a miss in a slow phase can be told from a slower program."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        total = 0
        for i in range(PROBE_ADDITIONS):
            total += i
        best = min(best, time.perf_counter() - t0)
    return round(best * 1e3, 2)


def machine_info():
    """Cores, CPU model, Python/numpy/numba/scipy versions, date (UTC)."""
    import numba
    import scipy

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    return {
        "cores": os.cpu_count(),
        "cpu_model": cpu,
        "kernels_ahead_of_time": ensure_aot_kernels(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
        "load_avg_1min_at_start": load,
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


# ---------------------------------------------------------------------------------------------
# Test motion: an ideal IMU on a body moving in all axes (known states and derivatives)
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MultiAxisMotion:
    """Sums of sines in roll, pitch, yaw and heave: rigid-body states known in closed form.

    Frequencies 0.03-1.2 Hz (the band of rotorcraft attitude/heave responses to turbulence)
    and amplitudes of a few degrees and ~0.5 m/s^2, so the nonlinear model's cross products and
    all three conflict axes are exercised.  ``imu(t)`` has the interface of
    :class:`kinetosis_ros.io.synthetic.SineMotion`, so the score helper's bag writer accepts it.
    """

    scale: float = 1.0

    # (amplitude, frequency Hz, phase rad) per component
    _ROLL = ((0.06, 0.11, 0.0), (0.03, 0.37, 1.0), (0.01, 1.1, 2.0))
    _PITCH = ((0.05, 0.19, 0.5), (0.02, 0.53, 1.5), (0.008, 1.2, 0.3))
    _YAW_RATE = ((0.04, 0.07, 0.2), (0.02, 0.29, 2.2))
    _HEAVE = ((0.5, 0.2, 0.0), (0.3, 0.61, 0.7), (0.1, 0.03, 1.9))

    @staticmethod
    def _sines(spec, t, scale):
        """Value, first and second derivative of sum a sin(2 pi f t + p)."""
        y = np.zeros_like(t)
        dy = np.zeros_like(t)
        ddy = np.zeros_like(t)
        for a, f, p in spec:
            w = 2 * np.pi * f
            arg = w * t + p
            y += scale * a * np.sin(arg)
            dy += scale * a * w * np.cos(arg)
            ddy -= scale * a * w * w * np.sin(arg)
        return y, dy, ddy

    def states(self, t_s):
        """``(states, state_derivatives)`` (T, 9), ``u v w p q r phi theta psi`` FRD / NED."""
        t = np.asarray(t_s, float)
        phi, dphi, ddphi = self._sines(self._ROLL, t, self.scale)
        theta, dtheta, ddtheta = self._sines(self._PITCH, t, self.scale)
        r, dr, _ = self._sines(self._YAW_RATE, t, self.scale)
        wdot, dwdot, _ = self._sines(self._HEAVE, t, self.scale)
        x = np.zeros(t.shape + (9,))
        xdot = np.zeros_like(x)
        # p, q are the Euler rates (small-angle kinematics): the benchmark needs realistic
        # content in every axis, not exact attitude kinematics; the IMU is then computed exactly
        # from these states (specific force, rates, orientation).
        x[..., 3], xdot[..., 3] = dphi, ddphi
        x[..., 4], xdot[..., 4] = dtheta, ddtheta
        x[..., 5], xdot[..., 5] = r, dr
        x[..., 6], xdot[..., 6] = phi, dphi
        x[..., 7], xdot[..., 7] = theta, dtheta
        # psi: integral of r (closed form per component)
        psi = np.zeros_like(t)
        for a, f, p in self._YAW_RATE:
            w = 2 * np.pi * f
            psi += self.scale * a / w * (np.cos(p) - np.cos(w * t + p))
        x[..., 8], xdot[..., 8] = psi, r
        # heave velocity w = integral of wdot (zero mean part), body FRD
        w_vel = np.zeros_like(t)
        for a, f, p in self._HEAVE:
            om = 2 * np.pi * f
            w_vel -= self.scale * a / om * np.cos(om * t + p)
        x[..., 2], xdot[..., 2] = w_vel, wdot
        return x, xdot

    def imu(self, t_s):
        """Ideal IMU ``(specific_force_flu, angular_velocity_flu, orientation_xyzw)``."""
        from kinetosis_ros.models.frames import imu_from_body_states

        return imu_from_body_states(*self.states(t_s), g=STANDARD_GRAVITY_MPS2)


def imu_arrays(duration_s, rate_hz=100.0, motion=None):
    """``(t_s, specific_force_flu, angular_velocity_flu, orientation_xyzw)`` of ``motion``."""
    motion = motion or MultiAxisMotion()
    n = int(round(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    s, w, q = motion.imu(t)
    return t, s, w, q


# ---------------------------------------------------------------------------------------------
# Caches and subprocesses
# ---------------------------------------------------------------------------------------------
def cache_dir():
    """Where generated bags are kept between runs (``$KINETOSIS_BENCH_CACHE`` or the temp dir)."""
    root = Path(os.environ.get("KINETOSIS_BENCH_CACHE")
                or Path(tempfile.gettempdir()) / "kinetosis_bench_cache")
    root.mkdir(parents=True, exist_ok=True)
    return root


def cache_key(**params):
    """Short stable hash of generation parameters (and the generator's version)."""
    text = json.dumps(params, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_RSS_WRAPPER = r"""
import os, sys, time
pid = os.fork()
if pid == 0:
    try:
        os.execvp(sys.argv[1], sys.argv[1:])
    finally:
        os._exit(127)
peak = {"RssAnon:": 0, "RssFile:": 0}
while True:
    done, status, usage = os.wait4(pid, os.WNOHANG)
    if done:
        break
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                key = line.split(None, 1)[0]
                if key in peak:
                    peak[key] = max(peak[key], int(line.split()[1]))
    except OSError:
        pass
    time.sleep(0.02)
sys.stderr.write("\nBENCH_MAXRSS_KB %d %d %d %.4f\n"
                 % (usage.ru_maxrss, peak["RssAnon:"], peak["RssFile:"],
                    usage.ru_utime + usage.ru_stime))
sys.exit(os.waitstatus_to_exitcode(status))
"""
"""Runs the measured command as its grandchild: ``ru_maxrss`` carries over the high-water mark
of the address space replaced at exec, which for a child spawned (vfork) by this big benchmark
process is this process's own peak.  Forked from a small wrapper it is the wrapper's ~10 MB.
The wrapper also samples the child's anonymous and file-backed RSS every 20 ms (their peaks),
to tell memory the command allocates from mapped library pages (whose resident share depends
on the page cache: libllvmlite.so alone maps 40-100 MB)."""


def warm_page_cache(paths):
    """Read every file under ``paths`` (files or directories) once, so that the run timed
    next finds its input in the page cache; returns ``(mb_read, seconds)``.

    Why before every timed run: this VM's kernel pages out file pages that have not been used
    for about a minute (DAMON's ``pageout`` scheme on non-anonymous memory,
    /sys/kernel/mm/damon/admin), and reading a page back costs system CPU: a 127 MB bag read
    in 0.26-0.29 s cold against 0.02 s cached, and the first 24-bag fleet run after a pause
    took 15.1 s against 6.7 s (2026-12-17).  Without it, whichever side of a comparison runs
    first pays the disk for both, and a case of one round favours the side that runs second.
    """
    t0 = time.perf_counter()
    total = 0
    for path in map(Path, paths):
        files = sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]
        for file in files:
            with open(file, "rb", buffering=0) as f:
                while chunk := f.read(1 << 24):
                    total += len(chunk)
    return total / 2**20, time.perf_counter() - t0


def run_measured(argv, env=None, timeout_s=600.0, cwd=None, details=None, warm=()):
    """Run a subprocess; returns ``(returncode, wall_s, peak_rss_mb, stdout, stderr)``.

    ``warm``: files or directories read just before (:func:`warm_page_cache`, not timed; its
    seconds go to ``details['warm_s']``: about 0.2 s per GB when they were cached, 0.57-0.74 s
    for the 3.2 GB fleet here, 5.4 s when they were not).

    Peak RSS is the command's own ``ru_maxrss`` (see :data:`_RSS_WRAPPER`); wall time includes
    the wrapper's start (~20 ms).  ``details`` (a dict) receives the sampled peaks
    ``peak_rss_anon_mb`` and ``peak_rss_file_mb``, and ``cpu_s``: the command's user + system
    CPU time, its own and its waited-for children's (pool workers) -- on a loaded machine the
    steadier measure of the work done.
    """
    full = [sys.executable, "-c", _RSS_WRAPPER, *argv]
    if warm:
        warm_mb, warm_s = warm_page_cache(warm)
        if details is not None:
            details["warm_s"], details["warm_mb"] = warm_s, warm_mb
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(full, env=env, cwd=cwd, capture_output=True, timeout=timeout_s,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"{argv[:4]}... did not finish within {timeout_s:.0f} s") from exc
    wall = time.perf_counter() - t0
    err = proc.stderr.decode(errors="replace")
    rss_mb = None
    head, sep, tail = err.rpartition("BENCH_MAXRSS_KB ")
    if sep:
        fields = tail.split()
        rss_mb = int(fields[0]) / 1024.0
        if details is not None:
            details["peak_rss_anon_mb"] = int(fields[1]) / 1024.0
            details["peak_rss_file_mb"] = int(fields[2]) / 1024.0
            details["cpu_s"] = float(fields[3])
        err = head
    return proc.returncode, wall, rss_mb, proc.stdout.decode(errors="replace"), err


def ensure_aot_kernels():
    """Build the ahead-of-time kernels for these sources if they are not (``kinetosis kernels
    --build``, as scripts/bootstrap.sh does on install), so that every case measures what an
    installed ``kinetosis`` runs; True when they are built."""
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "kernels", "--build",
                          "--json"], capture_output=True, text=True, timeout=900,
                         env=python_env())
    try:
        built = bool(json.loads(run.stdout)["built"])
    except (ValueError, KeyError):
        built = False
    if not built:
        log(f"kernels: not built ahead of time, the cases run numba's JIT: {run.stderr.strip()}")
    return built


def python_env(**overrides):
    """Environment for Python children: this interpreter's, unbuffered, plus ``overrides``.

    Without ``PYTHONDONTWRITEBYTECODE`` (some sandboxes set it): an installed package has its
    bytecode compiled (pip does it on install; an editable one on its first import), and a
    child that compiled ~60 modules from source on every start would add ~0.3 s to each
    ``kinetosis`` run that no user pays.  The first round of a case writes it."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.update({k: str(v) for k, v in overrides.items()})
    return env
