"""``kinetosis ros-install``: make a Python prefix (a venv) an ament prefix for ``ros2 run``.

A wheel install already ships these files through setup.py's data_files; an editable install
(``pip install -e``) does not, so scripts/bootstrap.sh runs this command after it.
"""
import os
import shutil
import sys
from pathlib import Path

from kinetosis_ros.cli.output import emit_json
from kinetosis_ros.errors import InputError
from kinetosis_ros.executables import NODES, PACKAGE, wrapper_source


def register(subparsers):
    p = subparsers.add_parser(
        "ros-install", epilog="example: kinetosis ros-install --prefix install/",
        help="write the ament index entry and lib/kinetosis_ros node executables",
        description="Write <prefix>/share/ament_index/.../kinetosis_ros, share/kinetosis_ros "
                    "(package.xml, config, launch) and lib/kinetosis_ros/<node> wrappers, so that "
                    "`ros2 run kinetosis_ros <node>` works with AMENT_PREFIX_PATH=<prefix>.")
    p.add_argument("--prefix", default=sys.prefix, help="install prefix (default: this Python's, %(default)s)")
    p.add_argument("--json", action="store_true", help="print the written paths as JSON")
    p.set_defaults(func=cmd_ros_install)


def source_root():
    """The project checkout this package runs from (editable installs), or None."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "package.xml").is_file() else None


def install_ament_files(prefix, interpreter=sys.executable):
    prefix = Path(prefix)
    root = source_root()
    if root is None:
        raise InputError("package.xml not found next to the package: not an editable install; "
                         "a wheel install already has these files")
    written = []
    index = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    index.parent.mkdir(parents=True, exist_ok=True)
    index.touch()
    written.append(index)
    share = prefix / "share" / PACKAGE
    share.mkdir(parents=True, exist_ok=True)
    shutil.copy2(root / "package.xml", share / "package.xml")
    written.append(share / "package.xml")
    for sub in ("config", "launch"):
        if (root / sub).is_dir():
            shutil.copytree(root / sub, share / sub, dirs_exist_ok=True)
            written.append(share / sub)
    lib = prefix / "lib" / PACKAGE
    lib.mkdir(parents=True, exist_ok=True)
    for name, module in NODES.items():
        path = lib / name
        path.write_text(wrapper_source(name, module, interpreter), encoding="utf-8")
        os.chmod(path, 0o755)
        written.append(path)
    return written


def cmd_ros_install(args):
    written = install_ament_files(args.prefix)
    if args.json:
        emit_json({"prefix": str(args.prefix), "written": [str(p) for p in written]})
    else:
        for p in written:
            print(p)
        print(f"export AMENT_PREFIX_PATH={args.prefix}${{AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}}")
    return 0
