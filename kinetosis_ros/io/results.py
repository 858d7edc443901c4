"""Where ``kinetosis score --out`` writes the scored series: CSV, Parquet or a result bag.

All sinks are streamed (one block per scored chunk) into a temporary path that is renamed into
place only when scoring succeeded (:func:`kinetosis_ros.io.bags.atomic_output`).

Result bag (rosbag2, MCAP storage, standard message types only, the topics and layout of the
``kinetosis_estimator`` node so the same Foxglove layout opens both):

* ``/kinetosis/fmss/<model>``: ``geometry_msgs/Vector3Stamped``, ``x`` = FMSS (0..20),
  ``y`` = conflict norm |dv| (m/s^2), ``z`` = Hill drive ``P h`` (the FMSS the lag tends to);
* ``/kinetosis/msi/in1``: the same for the IN1 model, ``x`` = MSI (%), ``z`` = ``P h`` with
  P = 85 %;
* ``/kinetosis/conflict/<model>``: ``geometry_msgs/Vector3Stamped``, conflict dv in
  ``base_link`` (= head frame E), m/s^2.

Header stamps (and log times) are the resampling grid, ``t0 + k dt``: the input stamps for
uniformly sampled input.

CSV / Parquet columns: ``stamp_ns``, ``t_s`` (from the first sample), ``fmss_<model>`` (IN1:
``msi_pct_in1``), ``conflict_<model>_x|y|z``; the CSV also ``partial`` (1 on every row of a
partial result).

Partial results (a truncated or damaged bag, a model restart; see docs/faults.md) are labelled
in every output: CSV column ``partial`` = 1, Parquet file metadata ``kinetosis.partial`` =
``true`` with ``kinetosis.partial_reasons``, result bag ``custom_data`` ``kinetosis.partial``
(metadata.yaml and its copy inside the MCAP) = the reasons.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from kinetosis_ros.contract import IN1_MODEL, FRAME_BODY, absolute, model_topic, score_topic
from kinetosis_ros.errors import InputError
from kinetosis_ros.io import ros_messages as rm



def _severity(model="nonlinear"):
    """The severity stage (Hill b, n, P) of a model: P = 20 (FMSS) or 85 % (IN1's MSI)."""
    from kinetosis_ros.models.parameters import IN1Params, SVCParams

    return (IN1Params() if model == IN1_MODEL else SVCParams()).severity


def score_column(model):
    """CSV/Parquet column of a model's score: ``fmss_<model>``, IN1's ``msi_pct_in1``."""
    return f"msi_pct_{model}" if model == IN1_MODEL else f"fmss_{model}"


def hill_drive(conflict, severity=None):
    """``(|dv|, P h(|dv|))`` of conflict vectors (..., 3): what the estimator publishes in y, z."""
    sev = severity or _severity()
    norm = np.linalg.norm(conflict, axis=-1)
    ratio = (norm / sev.b_mps2) ** sev.n
    return norm, sev.P * ratio / (1.0 + ratio)


PARTIAL_METADATA_KEY = "kinetosis.partial"
PARTIAL_REASONS_KEY = "kinetosis.partial_reasons"


def columns(models):
    cols = ["stamp_ns", "t_s"] + [score_column(m) for m in models]
    for m in models:
        cols += [f"conflict_{m}_{axis}" for axis in "xyz"]
    return cols


def partial_text(reasons):
    return "; ".join(reasons)


def _block(t_ns, fmss, conflict, models, t0_ns):
    parts = [np.asarray(t_ns, float)[:, None], ((np.asarray(t_ns) - t0_ns) * 1e-9)[:, None]]
    parts += [np.asarray(fmss[m])[:, None] for m in models]
    parts += [np.asarray(conflict[m]) for m in models]
    return np.hstack(parts)


class CsvSink:
    def __init__(self, path):
        self.path = Path(path)
        self._file = None

    def open(self, models):
        self.models = list(models)
        self._file = open(self.path, "w", encoding="utf-8", newline="")
        self._file.write(",".join(columns(self.models) + ["partial"]) + "\n")
        self._t0 = None

    def write(self, t_ns, fmss, conflict):
        if self._t0 is None:
            self._t0 = int(t_ns[0])
        import io

        # Stamps as exact integers (epoch ns do not fit a float64 exactly), the rest as text.
        block = _block(t_ns, fmss, conflict, self.models, self._t0)[:, 1:]
        text = io.StringIO()
        np.savetxt(text, block, delimiter=",", fmt=["%.6f"] + ["%.9g"] * (block.shape[1] - 1))
        lines = text.getvalue().splitlines()
        # ``partial`` is 0 while streaming; close() rewrites it when the result turns out partial.
        self._file.write("".join(f"{int(t)},{line},0\n"
                                 for t, line in zip(np.asarray(t_ns, np.int64).tolist(), lines)))

    def close(self, partial_reasons=None):
        if self._file is None:
            return
        self._file.close()
        self._file = None
        if partial_reasons:
            self._mark_partial()

    def _mark_partial(self):
        tmp = self.path.with_name(self.path.name + ".partial")
        with open(self.path, encoding="utf-8") as src, \
                open(tmp, "w", encoding="utf-8", newline="") as dst:
            dst.write(src.readline())
            for line in src:
                dst.write(line[:-2] + "1\n")
        tmp.replace(self.path)


class ParquetSink:
    """Parquet via pyarrow (optional extra ``parquet``), one row group per chunk."""

    def __init__(self, path):
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise InputError("writing Parquet needs pyarrow: pip install 'kinetosis_ros[parquet]'"
                             " (or write .csv)") from None
        self.path = Path(path)
        self._writer = None

    def open(self, models):
        self.models = list(models)
        self._t0 = None

    def write(self, t_ns, fmss, conflict):
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self._t0 is None:
            self._t0 = int(t_ns[0])
        t_ns = np.asarray(t_ns, np.int64)
        data = {"stamp_ns": t_ns, "t_s": (t_ns - self._t0) * 1e-9}
        for m in self.models:
            data[score_column(m)] = np.asarray(fmss[m], float)
        for m in self.models:
            for i, axis in enumerate("xyz"):
                data[f"conflict_{m}_{axis}"] = np.asarray(conflict[m][:, i], float)
        table = pa.table(data)
        if self._writer is None:
            self._writer = pq.ParquetWriter(str(self.path), table.schema)
        self._writer.write_table(table)

    def close(self, partial_reasons=None):
        if self._writer is None:
            return
        self._writer.add_key_value_metadata({
            PARTIAL_METADATA_KEY: "true" if partial_reasons else "false",
            PARTIAL_REASONS_KEY: partial_text(partial_reasons or [])})
        self._writer.close()
        self._writer = None


class BagSink:
    """Result bag with the estimator's topics (see module docstring)."""

    def __init__(self, path):
        from kinetosis_ros.io.bags import ResultBagWriter

        self._writer = ResultBagWriter(path)
        self.types = rm.typestore_types(self._writer.typestore)
        self._open = False

    def open(self, models):
        self.models = list(models)
        self.severity = {m: _severity(m) for m in self.models}
        self._writer.__enter__()
        self._open = True

    def write(self, t_ns, fmss, conflict):
        for m in self.models:
            norm, drive = hill_drive(conflict[m], self.severity[m])
            fmss_topic, conflict_topic = (absolute(score_topic(m)),
                                          absolute(model_topic("conflict", m)))
            for i, stamp in enumerate(np.asarray(t_ns, np.int64).tolist()):
                self._writer.write(fmss_topic, rm.build_vector3_stamped(
                    self.types, stamp, FRAME_BODY, (fmss[m][i], norm[i], drive[i])), stamp)
                self._writer.write(conflict_topic, rm.build_vector3_stamped(
                    self.types, stamp, FRAME_BODY, conflict[m][i]), stamp)

    def close(self, partial_reasons=None):
        if self._open:
            if partial_reasons:
                self._writer.set_partial(partial_text(partial_reasons))
            self._writer.__exit__(None, None, None)
            self._open = False


def sink_for(path):
    """Sink class by the output name: ``.csv``, ``.parquet``, anything else a rosbag2 dir."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return CsvSink
    if suffix in (".parquet", ".pq"):
        return ParquetSink
    return BagSink
