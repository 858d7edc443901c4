"""The tail of every command: ``--json`` documents, text numbers, files written, progress.

One home for how a command reports, so that every command reads the same (test/test_cli_output.py
checks them all):

- :func:`emit_json` -- one JSON document on stdout; numpy values become plain numbers, NaN and
  Inf become ``null`` (never invalid JSON);
- :func:`sig` -- a number in text to significant digits (JSON keeps full precision);
  :func:`plural` -- '1 bag', '2 bags';
- :func:`wrote` -- record a file the command wrote; ``kinetosis`` lists them on stderr at the end
  (:func:`report_written`) and the ``--json`` document carries them under ``"written"``;
- :func:`progress` -- a progress bar on stderr (stdout stays the result).
"""
import json
import math
import sys

import numpy as np


def to_jsonable(obj):
    """``obj`` with numpy arrays and scalars as Python lists and numbers, NaN/Inf as None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()          # a numpy NaN too must become null, not break the JSON
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit_json(document, stream=None):
    """Write one JSON document (numpy values converted; NaN/Inf become null) to stdout."""
    stream = stream or sys.stdout
    json.dump(to_jsonable(document), stream, indent=1, allow_nan=False)
    stream.write("\n")
    stream.flush()


def json_text(document):
    """The text :func:`emit_json` writes (for a file the command writes, e.g. report.json)."""
    import io

    buf = io.StringIO()
    emit_json(document, buf)
    return buf.getvalue()


def progress(iterable=None, total=None, desc=None, disable=None, unit="it"):
    """A tqdm progress bar on stderr; ``disable=None``: off when stderr is not a terminal
    (then tqdm is not even imported: ~0.1 s of a scripted ``kinetosis score``)."""
    if disable is None:
        disable = not _is_terminal(sys.stderr)
    if disable:
        return _NoProgress(iterable, total)
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, leave=False, unit=unit)


def _is_terminal(stream):
    try:
        return stream.isatty()
    except (AttributeError, ValueError):   # replaced or closed
        return False


class _NoProgress:
    """What a disabled tqdm bar does: iterate, count, nothing shown."""

    def __init__(self, iterable=None, total=None):
        self.iterable, self.total, self.n = iterable, total, 0

    def __iter__(self):
        return iter(self.iterable)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, n=1):
        self.n += n

    def set_description(self, desc=None, refresh=True):
        pass

    def close(self):
        pass


def sig(value, digits=3):
    """``value`` as text with ``digits`` significant digits (text output only; JSON keeps full
    precision): 0.00155 -> '0.00155', 24.27 -> '24.3', 0.2 -> '0.200', 1234.7 -> '1235'.
    Magnitudes below 1e-4 or of 1e7 and above use an exponent; NaN/None -> 'n/a'."""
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
