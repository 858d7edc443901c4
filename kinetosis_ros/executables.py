"""The package's ROS executables: name -> module with ``main()``.

Single source for setup.py (console scripts, ``lib/kinetosis_ros`` wrappers) and for
``kinetosis ros-install``.  Keep this file free of imports: setup.py reads it before the
package's dependencies are installed.
"""

PACKAGE = "kinetosis_ros"

NODES = {
    "plant_sim": "kinetosis_ros.nodes.plant_sim",
    "acah_controller": "kinetosis_ros.nodes.acah_controller",
    "kinetosis_estimator": "kinetosis_ros.nodes.kinetosis_estimator",
    "recorder": "kinetosis_ros.nodes.recorder",
    "bag_player": "kinetosis_ros.nodes.bag_player",
    "foxglove_view": "kinetosis_ros.nodes.foxglove_view",
}


def console_script(name):
    """The ``console_scripts`` entry point of node ``name``: the guarded start of
    ``kinetosis_ros.nodes.entry`` (not the module's ``main``, whose imports would run unguarded)."""
    return f"{name} = {PACKAGE}.nodes.entry:{name}"


def wrapper_source(name, module, interpreter):
    """Text of the ``lib/kinetosis_ros/<name>`` executable that ``ros2 run`` starts."""
    return (
        f"#!{interpreter}\n"
        f"# Generated for `ros2 run {PACKAGE} {name}`.\n"
        "from kinetosis_ros.nodes.entry import run  # guards the imports against Ctrl-C\n"
        f"run({module!r})\n"
    )
