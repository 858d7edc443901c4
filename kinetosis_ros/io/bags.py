"""Reading bags (rosbag2 MCAP/SQLite3 directories, bare ``.mcap`` files, ROS 1 ``.bag``) and
writing result bags atomically.

MCAP messages are always read by the one robust record-by-record reader,
:mod:`kinetosis_ros.io.mcap_records`: it stops at the first undecodable record or chunk (a file
cut short by a crash or a copy, flipped bytes) and says how far it got; the bag is then
*partial* (:attr:`BagReader.partial_reasons`) and every caller labels its results so
(``kinetosis score`` exits 1).  ``rosbags.highlevel.AnyReader`` supplies the topics and
counts from the MCAP summary when it can open the bag (the counts cross-check that no chunk
went missing silently), and reads SQLite3 and ROS 1 bags; a rosbag2 directory without
``metadata.yaml`` (killed recorder) is streamed without it.

Messages are always streamed in chunks of raw (serialised) bytes; a whole bag is never loaded.
"""
from __future__ import annotations

import os
import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinetosis_ros.contract import NS_PER_S
from kinetosis_ros.errors import InputError
from kinetosis_ros.io.ros_messages import default_typestore

BAG_SUFFIXES = (".mcap", ".bag", ".db3")


@dataclass
class TopicInfo:
    topic: str
    msgtype: str
    count: int | None  # None when unknown (streamed MCAP before the first pass)


PARTIAL_KEY = "kinetosis.partial"
"""rosbag2 ``custom_data`` key (metadata.yaml, and the MCAP copy of it) that labels a bag as a
partial recording; its value is the reason.  ``recorder --repair`` writes it, every reader here
honours it, so a repaired truncated bag still scores as partial."""


@dataclass
class BagReader:
    """A readable bag. Use :func:`open_bag` (a context manager) to make one.

    Attributes
    ----------
    path : Path the user gave
    topics : dict topic -> TopicInfo
    is_cdr : True for ROS 2 (CDR) payloads, False for ROS 1 serialisation
    notes : human-readable remarks about how the bag was read (go into the quality report)
    """

    path: Path
    topics: dict
    is_cdr: bool
    notes: list = field(default_factory=list)
    _backend: object = None
    _labels: list = field(default_factory=list)
    malformed: int = 0
    first_malformed: tuple | None = None
    stream_frames: dict = field(default_factory=dict)  # topic -> frame_id of its first message

    @property
    def partial_reasons(self):
        """Why only part of the recording was read (damage found so far, or a label written
        by ``recorder --repair``); empty for a complete bag."""
        backend = self._backend
        malformed = []
        if self.malformed:
            t_ns, reason = self.first_malformed
            malformed = [f"{self.malformed} undecodable message(s) dropped (damaged payload; "
                         f"first at log time {t_ns / 1e9:.6f} s: {reason})"]
        return list(dict.fromkeys([*self._labels, *backend.labels, *backend.damage,
                                   *malformed]))

    @property
    def reading_notes(self):
        """Remarks of the open and of the last pass over the messages (no summary, ...)."""
        return [*self.notes, *getattr(self._backend, "notes", [])]

    def note_malformed(self, log_time_ns, reason):
        """Count a message whose payload cannot be decoded (it is dropped by the caller)."""
        self.malformed += 1
        if self.first_malformed is None:
            self.first_malformed = (log_time_ns, reason)

    @property
    def reads_in_any_thread(self):
        """True when :meth:`batches` may run in another thread than the open (MCAP, read by
        kinetosis_ros itself); False for rosbags' readers (SQLite connections stay in the
        thread that opened them)."""
        return isinstance(self._backend, _McapBackend)

    @property
    def truncated(self):
        return bool(self.partial_reasons)

    def raw_messages(self, topics):
        """Iterate ``(topic, log_time_ns, raw_bytes)`` of the given topics in file order.

        Stops at the first record that cannot be decoded; :attr:`partial_reasons` says so.
        """
        self._check_topics(topics)
        yield from self._backend.raw_messages(list(topics))

    def _check_topics(self, topics):
        missing = [t for t in topics if t not in self.topics]
        if missing:
            raise InputError(f"{self.path}: no topic(s) {', '.join(missing)} "
                             f"(bag has: {', '.join(sorted(self.topics)) or 'none'})")

    def chunks(self, topics, chunk_size):
        """Lists of up to ``chunk_size`` ``(topic, log_time_ns, raw_bytes)`` tuples."""
        chunk = []
        for item in self.raw_messages(topics):
            chunk.append(item)
            if len(chunk) >= chunk_size:
                yield chunk
                chunk = []
        if chunk:
            yield chunk

    def batches(self, topics, chunk_size, threads=True):
        """:class:`~kinetosis_ros.io.mcap_batch.MessageBatch` of ``chunk_size`` messages of the
        given topics (the last one shorter), in file order: the same messages in the same
        groups as :meth:`chunks`, without a Python object per message where the backend reads
        whole MCAP chunks."""
        from kinetosis_ros.io.mcap_batch import MessageBatch, rebatch

        topics = list(topics)
        self._check_topics(topics)
        batched = getattr(self._backend, "message_batches", None)
        if batched is not None:
            yield from rebatch(batched(topics, threads), chunk_size)
            return
        for chunk in self.chunks(topics, chunk_size):
            yield MessageBatch.from_messages(chunk, topics)

    def deserialize(self, raw, msgtype):
        return self._backend.deserialize(raw, msgtype)


class _AnyReaderBackend:
    """rosbags for SQLite3 and ROS 1 bags; an error while iterating ends the stream as damage."""

    def __init__(self, reader):
        self.reader = reader
        self.damage = []
        self.labels = []

    def raw_messages(self, topics):
        connections = [c for c in self.reader.connections if c.topic in topics]
        try:
            for connection, t_ns, raw in self.reader.messages(connections=connections):
                yield connection.topic, int(t_ns), raw
        except Exception as exc:  # noqa: BLE001 - rosbags raises many types for damaged files
            self.damage.append(f"damaged bag: reading stopped at an undecodable record "
                               f"({type(exc).__name__}: {exc})")

    def deserialize(self, raw, msgtype):
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as exc:  # rosbags raises several types for bad payloads
            raise InputError(f"cannot deserialise a {msgtype} message: {exc}") from None


class _McapBackend:
    """Every MCAP file is read by :mod:`kinetosis_ros.io.mcap_records`: record by record,
    stopping at the first damage.  ``summary_counts`` (from the MCAP summary, when it could be
    read) cross-checks that nothing went missing silently."""

    def __init__(self, files, typestore, summary_counts=None, deserializer=None):
        from kinetosis_ros.io.mcap_records import Scan

        self.scans = [Scan(f) for f in files]
        self.typestore = typestore
        self.summary_counts = summary_counts
        self._deserializer = deserializer
        self.damage = []
        self.labels = []
        self.notes = []

    def close(self):
        close = getattr(self._deserializer, "close", None)
        if close is not None:
            close()

    def scan_topics(self):
        """One pass over the files: topics, types and counts (when there is no summary)."""
        counts = {}
        for batch in self.message_batches(None):
            for k, n in enumerate(np.bincount(batch.topic_index, minlength=len(batch.topics))):
                counts[batch.topics[k]] = counts.get(batch.topics[k], 0) + int(n)
        return {c.topic: TopicInfo(c.topic, scan.msgtype(c) or "?", counts.get(c.topic, 0))
                for scan in self.scans for c in scan.channels.values()}

    def message_batches(self, topics, threads=True):
        """:class:`~kinetosis_ros.io.mcap_batch.MessageBatch` es of ``topics`` (all when None)
        in file order, one per MCAP chunk; ``batch.topics`` are topic names (``topics`` in
        their order when given)."""
        self.damage, self.notes = [], []
        names = None if topics is None else tuple(topics)
        wanted = None if topics is None else set(topics)
        read = {}
        for scan in self.scans:
            for batch in scan.batches(wanted, prefetch=threads):
                channel_topics = [c.topic for c in batch.topics]
                if names is None:
                    batch.topics = tuple(channel_topics)
                else:
                    lookup = np.array([names.index(t) for t in channel_topics], np.int16)
                    batch.topic_index, batch.topics = lookup[batch.topic_index], names
                counts = np.bincount(batch.topic_index, minlength=len(batch.topics))
                for k, n in enumerate(counts.tolist()):
                    read[batch.topics[k]] = read.get(batch.topics[k], 0) + n
                yield batch
            self.labels.extend(_labels_in_mcap_metadata(scan.report.metadata))
            if scan.report.unterminated and not scan.report.damaged:
                self.notes.append(f"MCAP file without summary: {scan.report.describe()}")
            if scan.report.damaged:
                self.damage.append(f"MCAP file is truncated or damaged: {scan.report.describe()}")
                return  # later files of a split bag would leave a hole: stop here
        self._cross_check(topics, read)

    def _messages(self, topics):
        for batch in self.message_batches(topics):
            for i, t_ns, data in zip(batch.topic_index.tolist(), batch.log_ns.tolist(),
                                     batch.raws()):
                yield batch.topics[i], t_ns, data

    def _cross_check(self, topics, read):
        if not self.summary_counts:
            return
        for topic in topics or self.summary_counts:
            expected, got = self.summary_counts.get(topic, 0), read.get(topic, 0)
            if got < expected:
                self.damage.append(f"damaged bag: the summary lists {expected} messages on "
                                   f"{topic}, the data section holds only {got} readable ones")

    def raw_messages(self, topics):
        yield from self._messages(set(topics))

    def deserialize(self, raw, msgtype):
        try:
            if self._deserializer is not None:
                return self._deserializer(raw, msgtype)
            return (self.typestore or default_typestore()).deserialize_cdr(raw, msgtype)
        except Exception as exc:
            raise InputError(f"cannot deserialise a {msgtype} message: {exc}") from None


def _labels_in_mcap_metadata(metadata):
    """The partial-recording label inside an MCAP's embedded rosbag2 metadata, if any."""
    text = metadata.get("rosbag2", {}).get("serialized_metadata")
    if not text:
        return []
    return _labels_in_metadata_yaml(text)


def _labels_in_metadata_yaml(text):
    if PARTIAL_KEY not in text:   # the label's key is not there: no need to parse the YAML
        return []
    import yaml

    try:
        doc = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return []
    info = doc.get("rosbag2_bagfile_information", doc) if isinstance(doc, dict) else {}
    custom = (info.get("custom_data") if isinstance(info, dict) else None) or {}
    reason = custom.get(PARTIAL_KEY) if isinstance(custom, dict) else None
    return [f"partial recording (labelled by recorder --repair): {reason}"] if reason else []


def _natural_key(path):
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.name)]


def _mcap_files(path: Path):
    if path.is_file():
        return [path]
    return sorted(path.glob("*.mcap"), key=_natural_key)


def _check_readable(path: Path):
    """InputError naming the path when the OS refuses to read it (permission denied)."""
    targets = [path] + (sorted(path.iterdir()) if path.is_dir() and os.access(path, os.X_OK)
                        else [])
    for target in targets:
        if not os.access(target, os.R_OK | (os.X_OK if target.is_dir() else 0)):
            raise InputError(f"{target}: permission denied (cannot read the bag)")


def _check_format(path: Path):
    """Bad input early and clearly: a file named .mcap that is not MCAP says what it is."""
    from kinetosis_ros.io.mcap_records import check_magic, describe_content

    if not path.is_file():
        return
    with open(path, "rb") as f:
        head = f.read(16)
    if not head:
        raise InputError(f"{path}: cannot read bag: empty file (0 bytes)")
    if path.suffix == ".bag":
        if not head.startswith(b"#ROSBAG"):
            raise InputError(f"{path}: cannot read bag: not a ROS 1 bag "
                             f"({describe_content(head)})")
    elif path.suffix == ".mcap" or head.startswith(b"\x89MCAP"):
        check_magic(path, head)


@contextmanager
def open_bag(path, typestore=None):
    """Open a bag for streaming; raise InputError (naming the path) when it cannot be read.

    Parameters
    ----------
    path : rosbag2 directory, ``.mcap`` file, ROS 1 ``.bag`` file (or a ``.db3`` inside a
        rosbag2 directory).
    typestore : rosbags typestore for bags without embedded definitions (default ROS 2 Jazzy).

    A damaged MCAP is read up to its first undecodable record; the reader's
    :attr:`BagReader.partial_reasons` then say where and why (the callers label their results).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such bag (file or directory)")
    _check_readable(path)
    _check_format(path)
    open_path = path.parent if path.suffix == ".db3" else path
    has_metadata = (open_path / "metadata.yaml").exists() if open_path.is_dir() else False
    if open_path.is_dir() and not has_metadata and not _mcap_files(open_path):
        raise InputError(f"{path}: not a bag (directory without metadata.yaml or .mcap files)")
    labels = []
    if has_metadata:
        labels = _labels_in_metadata_yaml((open_path / "metadata.yaml").read_text(
            encoding="utf-8", errors="replace"))
    mcaps = _mcap_files(open_path) if open_path.suffix != ".bag" else []
    reader, first_error = None, None
    if open_path.is_dir() and not has_metadata:
        first_error = "no metadata.yaml"   # killed recorder: only the MCAP stream is there
    else:
        fast = _summary_bag(path, open_path, mcaps, typestore, labels)
        if fast is not None:
            try:
                yield fast
            finally:
                fast._backend.close()
            return
        reader, first_error = _open_any_reader(open_path, typestore or default_typestore())
    try:
        yield _bag_reader(path, reader, mcaps, typestore or default_typestore(), first_error,
                          labels)
    finally:
        if reader is not None:
            reader.close()


def _summary_bag(path, open_path, mcaps, typestore, labels):
    """A complete MCAP bag read without rosbags: topics, types and counts from the files'
    summary sections (:func:`~kinetosis_ros.io.mcap_records.read_summary`), the messages by
    the one record reader.  None when any file has no summary that checks out (killed
    recorder, cut copy, damage) or the rosbag2 metadata is not an MCAP bag's: the caller then
    opens it with rosbags as before.  rosbags is imported only if a message needs its generic
    deserialiser (types other than the batch-decoded Imu)."""
    from kinetosis_ros.io.mcap_records import read_summary

    if not mcaps or (open_path.is_dir() and not _is_mcap_metadata(open_path)):
        return None
    summaries = [read_summary(f) for f in mcaps]
    if any(s is None for s in summaries):
        return None
    topics = {}
    for summary in summaries:
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or channel.message_encoding != "cdr":
                return None   # not a ROS 2 bag of this reader's kind: rosbags decides
            info = topics.setdefault(channel.topic, TopicInfo(channel.topic, schema.name, 0))
            if info.msgtype != schema.name:
                return None
            info.count += summary.channel_counts.get(cid, 0)
    counts = {t: i.count for t, i in topics.items()}
    backend = _McapBackend(mcaps, typestore, counts, deserializer=_LazyAnyReader(open_path,
                                                                                typestore))
    return BagReader(path, topics, True, _backend=backend, _labels=labels)


def _is_mcap_metadata(directory):
    try:
        text = (directory / "metadata.yaml").read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    plain = _plain_info_scalars(text, ("storage_identifier", "compression_mode"))
    if plain is not None:
        return plain["storage_identifier"] == "mcap" and not plain["compression_mode"]
    import yaml

    try:
        doc = yaml.safe_load(text)
        info = doc["rosbag2_bagfile_information"]
        return info.get("storage_identifier") == "mcap" and not info.get("compression_mode")
    except (yaml.YAMLError, KeyError, TypeError, AttributeError):
        return False


_INFO_KEY = "rosbag2_bagfile_information:"
_PLAIN_VALUE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_NEXT_KEY = re.compile(r"  [A-Za-z_]")
_YAML_WORDS = {"null", "true", "false", "yes", "no", "on", "off", "y", "n"}
"""Plain words YAML (PyYAML: 1.1) reads as null or a boolean, not as a string."""


def _plain_info_scalars(text, keys):
    """``{key: value}`` of plain one-line entries of rosbag2's metadata (``  key: value`` right
    under ``rosbag2_bagfile_information:``, the form rosbag2, rosbags and our recorder write),
    or None when the text is not that simple (then the caller parses the YAML: importing
    PyYAML and parsing cost ~40 ms of a 0.6 s score).  Each key must occur exactly once; its
    value be empty, an empty quoted string or a plain word YAML reads as a string, and the
    next line another key of the mapping; nothing may sit at the top level beside the one
    mapping, and no anchors, aliases, tags or tabs.  (A metadata.yaml that is not YAML at all
    elsewhere still gets its two plain keys read: the MCAP files are then read as MCAP.)"""
    body = [line for line in text.splitlines()
            if line.strip() and not line.lstrip().startswith("#")]
    if not body or body[0] != _INFO_KEY or any(not line.startswith(" ") for line in body[1:]):
        return None
    if any(char in text for char in "\t&*!"):
        return None
    found = {}
    for key in keys:
        prefix = f"  {key}:"
        hits = [i for i, line in enumerate(body) if line.startswith(prefix)]
        if len(hits) != 1:
            return None
        value, after = body[hits[0]][len(prefix):], body[hits[0] + 1:hits[0] + 2]
        if (value and not value.startswith(" ")) or (after and not _NEXT_KEY.match(after[0])):
            return None   # not "key: value", or the value goes on below (nested, multi-line)
        value = value.strip()
        if value in ("''", '""'):
            value = ""
        elif value and (not _PLAIN_VALUE.fullmatch(value) or value.lower() in _YAML_WORDS):
            return None
        found[key] = value
    return found


class _LazyAnyReader:
    """rosbags' deserialiser for a bag, opened on the first message that needs it (it reads
    the message definitions embedded in the bag, as when rosbags opened the bag itself)."""

    def __init__(self, path, typestore):
        self.path, self.typestore, self.reader = path, typestore, None

    def __call__(self, raw, msgtype):
        if self.reader is None:
            reader, error = _open_any_reader(self.path, self.typestore or default_typestore())
            if reader is None:
                raise InputError(f"{self.path}: cannot open for deserialising: {error}")
            self.reader = reader
        return self.reader.deserialize(raw, msgtype)

    def close(self):
        if self.reader is not None:
            self.reader.close()
            self.reader = None


def _open_any_reader(path, typestore):
    from rosbags.highlevel import AnyReader

    reader = AnyReader([path], default_typestore=typestore)
    try:
        reader.open()
    except Exception as exc:  # noqa: BLE001 - any failure -> read the MCAP stream, else report
        return None, f"{type(exc).__name__}: {exc}"
    return reader, None


def _bag_reader(path, reader, mcaps, typestore, first_error, labels):
    if reader is not None:
        topics = {}
        for c in reader.connections:
            info = topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0))
            info.count += int(getattr(c, "msgcount", 0) or 0)
        if not mcaps:   # SQLite3 or ROS 1
            return BagReader(path, topics, bool(reader.is2), _backend=_AnyReaderBackend(reader),
                             _labels=labels)
        counts = {t: i.count for t, i in topics.items()}
        backend = _McapBackend(mcaps, typestore, counts, reader.deserialize)
        return BagReader(path, topics, bool(reader.is2), _backend=backend, _labels=labels)
    if not mcaps:
        raise InputError(f"{path}: cannot read bag ({first_error})")
    backend = _McapBackend(mcaps, typestore)
    topics = backend.scan_topics()
    if not topics:
        reason = "; ".join(backend.damage) or "no channel records"
        raise InputError(f"{path}: cannot read bag: nothing readable ({reason}; {first_error})")
    notes = [f"read by streaming the MCAP records ({first_error})"]
    return BagReader(path, topics, True, notes=notes, _backend=backend, _labels=labels)


def scan_mcap(path):
    """Every complete record of one (possibly damaged, possibly still growing) MCAP file, by the
    one robust reader: ``(Scan, messages)`` with messages a list of ``(channel_id,
    log_time_ns, data)``; ``Scan.schemas``, ``.channels`` and ``.report`` say what was read
    and where it stopped.  A file not yet past its magic (a writer just created it) has no
    records; one that is not MCAP is an InputError."""
    from kinetosis_ros.io.mcap_records import MAGIC, Scan

    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if len(head) < len(MAGIC) and MAGIC.startswith(head):
        return None, []
    scan = Scan(path)
    return scan, [(channel.id, t_ns, data) for channel, t_ns, data in scan.messages()]


def playback_schedule(bag, topics, rate=1.0, start_offset_s=0.0):
    """Yield ``(due_s, topic, msgtype, cdr_bytes, log_ns)`` in bag order (ROS-free).

    ``due_s`` is the wall-clock offset from the start of playback at which the message is due.
    """
    if not rate > 0:
        raise InputError(f"rate must be positive, got {rate}")
    start_offset_ns = int(round(start_offset_s * NS_PER_S))
    first_ns = None
    convert = not bag.is_cdr
    store = default_typestore() if convert else None
    for topic, log_ns, raw in bag.raw_messages(topics):
        if first_ns is None:
            first_ns = log_ns
        rel = log_ns - first_ns - start_offset_ns
        if rel < 0:
            continue
        msgtype = bag.topics[topic].msgtype
        data = bytes(store.ros1_to_cdr(raw, msgtype)) if convert else bytes(raw)
        yield rel / NS_PER_S / rate, topic, msgtype, data, log_ns


def find_bags(directory, unreadable=None):
    """All bags under ``directory`` (recursively): rosbag2 dirs, ``.mcap`` and ``.bag`` files.

    A rosbag2 directory counts once (its ``.mcap``/``.db3`` files are not listed separately).
    Subdirectories that cannot be listed are appended to ``unreadable`` as ``(path, reason)``
    (a fleet lists them instead of skipping them silently).
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory")
    bags = []

    def on_error(exc):
        if unreadable is not None:
            unreadable.append((exc.filename, f"cannot list the directory: "
                                             f"{exc.strerror or exc}"))

    for root, dirs, files in os.walk(directory, onerror=on_error):
        root_path = Path(root)
        if "metadata.yaml" in files or (root_path != directory and
                                        any(f.endswith(".mcap") for f in files) and
                                        not dirs and _looks_like_bag_dir(root_path)):
            bags.append(root_path)
            dirs[:] = []
            continue
        bags.extend(root_path / f for f in sorted(files) if f.endswith((".mcap", ".bag")))
        dirs.sort()
    return sorted(bags)


def _looks_like_bag_dir(path: Path):
    # A killed recorder leaves <dir>/<dir>_0.mcap without metadata.yaml.
    return any(p.stem.startswith(path.name) for p in path.glob("*.mcap"))


# --------------------------------------------------------------------------------------------
# atomic output
# --------------------------------------------------------------------------------------------
@contextmanager
def atomic_output(final_path, overwrite=False):
    """Yield a temporary path next to ``final_path``; move it into place only on success.

    Nothing is left behind when the body raises (so no half-written results). Refuses to
    overwrite an existing path unless ``overwrite``; the old file or directory is then
    replaced only once the new one is complete.
    """
    import shutil   # here: a score never writes through this, and the imports cost ~8 ms
    import tempfile

    final_path = Path(final_path)
    if final_path.exists() and not overwrite:
        raise InputError(f"{final_path}: exists already (not overwriting; --force replaces it)")
    parent = final_path.parent if str(final_path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"{final_path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{final_path}: cannot write: directory {parent} is not writable "
                         "(permission denied)")
    try:
        tmp_dir = Path(tempfile.mkdtemp(prefix=f".{final_path.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise InputError(f"{final_path}: cannot write in {parent}: {exc.strerror or exc}") from None
    tmp_path = tmp_dir / final_path.name
    try:
        yield tmp_path
        if not tmp_path.exists():
            raise RuntimeError(f"nothing was written to {tmp_path}")
        try:
            if final_path.exists():    # overwrite: move the old one aside (removed with tmp_dir)
                os.replace(final_path, tmp_dir / f"{final_path.name}.old")
            os.replace(tmp_path, final_path)
        except OSError as exc:
            raise InputError(f"{final_path}: cannot move the result into place: "
                             f"{exc.strerror or exc}") from None
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


class ResultBagWriter:
    """rosbag2 MCAP writer (rosbags) with one connection per topic, standard message types."""

    def __init__(self, path, typestore=None):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.typestore = typestore or default_typestore()
        self._writer = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections = {}

    def __enter__(self):
        self._writer.open()
        return self

    def __exit__(self, *exc):
        self._writer.close()

    def set_partial(self, reason):
        """Label the bag a partial result (``custom_data``, see :data:`PARTIAL_KEY`)."""
        self._writer.set_custom_data(PARTIAL_KEY, reason)

    def write(self, topic, msg, t_ns):
        msgtype = msg.__msgtype__
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
            self._connections[topic] = connection
        self._writer.write(connection, int(t_ns), self.typestore.serialize_cdr(msg, msgtype))
