"""How every node process starts, whatever started it: ``python -m``, ``ros2 run`` (the
``lib/kinetosis_ros`` wrappers) or the console scripts pip and colcon generate.

A node module's imports take seconds on a fresh install (numba compiles its kernels).  SIGINT or
SIGTERM in that time must end the process at once with code 0, not with a KeyboardInterrupt
traceback (issue 14, defect 5).  ``python -m`` runs the module as ``__main__``, where its own
:func:`~kinetosis_ros.nodes.signals.startup_guard` covers the imports; the wrappers and the
console scripts import it as a library, so they start here, which guards the import itself.
Only the standard library and :mod:`~kinetosis_ros.nodes.signals` are imported before the guard.
"""
import importlib

from kinetosis_ros.executables import NODES
from kinetosis_ros.nodes.signals import startup_guard


def run(module):
    """Import the node ``module`` under the start-up guard, run its ``main()``, exit with its
    code (:func:`~kinetosis_ros.nodes.lifecycle.exit_node_process`)."""
    with startup_guard("__main__"):  # Ctrl-C while it loads: exit 0
        main = importlib.import_module(module).main
        from kinetosis_ros.nodes.lifecycle import exit_node_process
    exit_node_process(main())


def _entry_point(module):
    def entry():
        run(module)
    entry.__doc__ = f"Console script: run {module} (see :func:`run`)."
    return entry


# One function per node, named as the node: ``<node> = kinetosis_ros.nodes.entry:<node>``.
for _name, _module in NODES.items():
    globals()[_name] = _entry_point(_module)
