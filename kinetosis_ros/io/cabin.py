"""Reading a cabin file (``config/cabin.yaml``): seats and the IMU position, base_link metres.

The file format and its checks are :meth:`kinetosis_ros.models.cabin.Cabin.from_mapping`; this
module only reads the YAML and names the file in every error.
"""
from pathlib import Path

from kinetosis_ros.errors import InputError
from kinetosis_ros.models.cabin import Cabin


def load_cabin(path) -> Cabin:
    """The cabin of a YAML file; InputError (naming the file and the key) on any problem."""
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cabin file {path}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise InputError(f"cabin file {path}: not a UTF-8 text file") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"cabin file {path}: not valid YAML ({exc})") from None
    return Cabin.from_mapping(data, source=str(path))
