"""Helpers shared by the subcommands: JSON output, progress bars, figures."""
import json
import sys

import numpy as np


def _to_jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def emit_json(document, stream=None):
    """Write one JSON document (numpy values converted; NaN/Inf become null) to stdout."""
    stream = stream or sys.stdout
    json.dump(_to_jsonable(document), stream, indent=1, allow_nan=False)
    stream.write("\n")
    stream.flush()


def progress(iterable=None, total=None, desc=None, disable=None, unit="it"):
    """A tqdm progress bar on stderr (off when stderr is not a terminal and CI is set)."""
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, disable=disable, leave=False,
                unit=unit)


def matplotlib_pyplot():
    """pyplot with a non-interactive backend (commands write files, they never open windows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sig(value, digits=3):
    """``value`` as text with ``digits`` significant digits (text output only; JSON keeps full
    precision): 0.00155 -> '0.00155', 24.27 -> '24.3', 0.2 -> '0.200', 1234.7 -> '1235'.
    Magnitudes below 1e-4 or of 1e7 and above use an exponent; NaN/None -> 'n/a'."""
    import math

    if value is None:
        return "n/a"
    value = float(value)
    if not math.isfinite(value):
        return "n/a" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if value == 0.0:
        return "0" if digits <= 1 else "0." + "0" * (digits - 1)
    magnitude = abs(value)
    if magnitude < 1e-4 or magnitude >= 1e7:
        return f"{value:.{digits - 1}e}"
    exponent = math.floor(math.log10(magnitude))
    decimals = digits - 1 - exponent
    rounded = round(value, decimals)
    if rounded != 0.0 and math.floor(math.log10(abs(rounded))) > exponent:
        decimals -= 1          # 0.09996 rounds to 0.100, not 0.1000
    return f"{value:.{max(decimals, 0)}f}"


def plural(count, word, plural_word=None):
    """'1 bag', '2 bags'."""
    return f"{count} {word if count == 1 else (plural_word or word + 's')}"


WRITTEN = []
"""The files the running command wrote (``wrote``); ``kinetosis`` lists them on stderr at the end."""


def wrote(path, doc=None):
    """Record that the command wrote ``path`` (listed at its end; and in ``doc["written"]``,
    the ``--json`` document, when given). Returns ``path`` as text."""
    path = str(path)
    WRITTEN.append(path)
    if doc is not None:
        doc.setdefault("written", []).append(path)
    return path


def report_written(command, stream=None):
    """List the files the command wrote (``wrote``), one line each on stderr, and forget them."""
    stream = stream or sys.stderr
    for path in dict.fromkeys(WRITTEN):
        print(f"kinetosis {command}: wrote {path}", file=stream)
    WRITTEN.clear()
