"""Numeric CSV tables with a header row: the one reader of the commands that take CSV files."""
import csv

import numpy as np

from kinetosis_ros.errors import InputError


def read_csv_columns(path, choose):
    """Named float columns of a CSV file with a header row.

    Parameters
    ----------
    path : str or Path
    choose : sequence of str, or callable(header) -> sequence of str
        The columns wanted (a callable picks them from the header, e.g. defaults by position).

    Returns
    -------
    dict name -> float array (T,)

    Raises InputError naming the file and the problem: missing file, empty file, missing
    column, unreadable cell (by line and column), fewer than two rows.  Values are not checked for NaN here: the
    stamp and value checks of :func:`kinetosis_ros.models.timeseries.to_uniform` do that.
    """
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if not header:
                raise InputError(f"{path}: empty file (a header row is required)")
            header = [h.strip() for h in header]
            rows = list(reader)
    except OSError as exc:
        raise InputError(f"{path}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable CSV text file ({exc})") from None
    names = list(choose(header) if callable(choose) else choose)
    for name in names:
        if name is None or name not in header:
            raise InputError(f"{path}: no column {name!r}; columns are {header}")
    index = [header.index(n) for n in names]
    values = []
    for line, row in enumerate(rows, start=2):  # line 1 is the header
        if not row:
            continue
        try:
            values.append([float(row[i]) for i in index])
        except IndexError:
            raise InputError(f"{path}, line {line}: {len(row)} field(s), the header has "
                             f"{len(header)}") from None
        except ValueError:
            name, cell = next((n, row[i]) for n, i in zip(names, index) if not _is_number(row[i]))
            what = "empty cell" if not cell.strip() else f"not a number: {cell.strip()!r}"
            raise InputError(f"{path}, line {line}, column {name!r}: {what}") from None
    data = np.array(values, dtype=float).reshape(-1, len(names))
    if data.shape[0] < 2:
        raise InputError(f"{path}: need at least two data rows, got {data.shape[0]}")
    return {n: data[:, j] for j, n in enumerate(names)}


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True
