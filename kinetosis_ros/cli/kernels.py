"""``kinetosis kernels``: the compiled kernels' state, and building them ahead of time.

Scoring a bag spends most of its start-up in numba (import and loading its cache: ~1.5 s of
a ~3 s run on a one-hour bag).  ``kinetosis kernels --build`` compiles the scoring kernels
once into an extension module in the cache directory (``scripts/bootstrap.sh`` runs it); the
next runs load it in a millisecond and do not import numba.  See
:mod:`kinetosis_ros.models.jit`.
"""
import importlib
import sys
import time

from kinetosis_ros.cli.output import emit_json
from kinetosis_ros.models import jit

KERNEL_MODULES = (
    "kinetosis_ros.io.mcap_batch", "kinetosis_ros.io.imu_batch", "kinetosis_ros.io.resample",
    "kinetosis_ros.io.envelope",
    "kinetosis_ros.models.cabin", "kinetosis_ros.models.filters", "kinetosis_ros.models.frames",
    "kinetosis_ros.models.severity", "kinetosis_ros.models.svc_nonlinear",
    "kinetosis_ros.models.svc_linear",
    "kinetosis_ros.models.svc_in1",
)
"""The modules whose kernels declare an ahead-of-time signature (a test checks the list)."""

NOT_BUILT = 1


def register(subparsers):
    p = subparsers.add_parser(
        "kernels", epilog="example: kinetosis kernels --build   (then: kinetosis kernels --json)",
        help="the compiled kernels: ahead of time (built) or numba JIT; --build compiles them",
        description="Show whether the scoring kernels are compiled ahead of time for the current "
                    "sources (an extension module in the cache directory, loaded without "
                    "numba) or run through numba's JIT, and with --build compile them (about a "
                    "minute; needs numba and a C compiler). Exit 1 when they are not built.")
    p.add_argument("--build", action="store_true",
                   help="compile them now unless they are up to date")
    p.add_argument("--force", action="store_true", help="with --build: compile even if up to date")
    p.add_argument("--json", action="store_true", help="print the state as JSON")
    p.set_defaults(func=cmd_kernels)


def kernel_modules():
    """Import :data:`KERNEL_MODULES`; their kernels register themselves with jit."""
    for name in KERNEL_MODULES:
        importlib.import_module(name)
    return jit.aot_kernels()


def state():
    """What ``kinetosis kernels --json`` prints: the directory, whether it is built for these
    sources, and each kernel with its signature."""
    kernels = kernel_modules()
    directory = jit.aot_directory()
    manifest = jit.aot_manifest()
    built = manifest is not None and all(jit.aot_function(k) is not None
                                         for k in kernels.values())
    return {
        "directory": None if directory is None else str(directory),
        "source_key": jit.source_key(),
        "numba_installed": jit.numba_installed(),
        "aot_wanted": jit.aot_wanted(),
        "built": bool(built),
        "built_with_numba": None if manifest is None else manifest.get("numba"),
        "kernels": {name: k.signature for name, k in kernels.items()},
    }


def cmd_kernels(args):
    current = state()
    if args.build and (args.force or not current["built"]):
        if not jit.numba_installed():
            print("kinetosis kernels: numba is not installed: nothing to compile (the numpy "
                  "paths are used)", file=sys.stderr)
            return NOT_BUILT
        start = time.perf_counter()
        print(f"kinetosis kernels: compiling {len(current['kernels'])} kernels into "
              f"{current['directory']} (about a minute)", file=sys.stderr)
        try:
            jit.build_aot(progress=lambda what: print(f"  {what}", file=sys.stderr))
        except Exception as exc:  # noqa: BLE001 - pycc/distutils raise many kinds
            print(f"kinetosis kernels: not built ({type(exc).__name__}: {exc}); numba's JIT "
                  "is used instead", file=sys.stderr)
            return NOT_BUILT
        jit.forget_loaded()
        current = state()
        print(f"kinetosis kernels: built in {time.perf_counter() - start:.0f} s",
              file=sys.stderr)
    if args.json:
        emit_json(current)
    else:
        print(f"ahead of time: {'built' if current['built'] else 'not built'} "
              f"({current['directory']})")
        for name, signature in current["kernels"].items():
            print(f"  {name}: {signature}")
        if not current["built"]:
            print("(numba's JIT is used; `kinetosis kernels --build` compiles them)")
    return 0 if current["built"] else NOT_BUILT
