"""Run the reading side of a pipeline in a worker thread, a few items ahead of its consumer.

``kinetosis score`` reads and decodes a bag (decompression, the record walk, the compiled
Imu decoder: all without the GIL) while the models run on the previous batch: two cores
instead of one.  The consumer sees exactly the items, in exactly the order, that iterating
in its own thread would give, and the reader's exception at exactly its place; an exception
or Ctrl-C in the consumer stops the reader, which then closes its iterator in its own thread
(an MCAP scan unmaps its file there).
"""
from __future__ import annotations

import queue
import threading

_END = object()


def read_ahead(make_iterable, depth=2, name="kinetosis-read-ahead"):
    """Yield the items of ``make_iterable()``, iterated in a worker thread at most ``depth``
    items ahead.  Use it only for readers that may run in another thread (not SQLite)."""
    items = queue.Queue(maxsize=depth)
    stop = threading.Event()
    worker = threading.Thread(target=_produce, args=(make_iterable, items, stop), name=name,
                              daemon=True)
    worker.start()
    try:
        while True:
            entry = items.get()
            if entry is _END:
                return
            ok, value = entry
            if not ok:
                raise value
            yield value
    finally:
        stop_worker(worker, items, stop)   # it closes its iterator in its own thread


def put_unless_stopped(items, entry, stop):
    """Put ``entry`` into the bounded queue ``items``, waiting while it is full, unless
    ``stop`` is set first; True when it was put."""
    while not stop.is_set():
        try:
            items.put(entry, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


def stop_worker(worker, items, stop):
    """Set ``stop``, take what ``worker`` still puts into ``items`` (a waiting put returns)
    and wait until it has finished."""
    stop.set()
    while worker.is_alive():
        try:
            items.get(timeout=0.05)
        except queue.Empty:
            pass
    worker.join()


def _produce(make_iterable, items, stop):
    iterator = None
    try:
        iterator = iter(make_iterable())
        for item in iterator:
            if not put_unless_stopped(items, (True, item), stop):
                return
        put_unless_stopped(items, _END, stop)
    except BaseException as exc:  # noqa: BLE001 - handed over and raised by the consumer
        put_unless_stopped(items, (False, exc), stop)
    finally:
        close = getattr(iterator, "close", None)
        if close is not None:
            close()

