"""io/read_ahead: a reader in a worker thread gives the consumer exactly what iterating in its
own thread gives -- the items in order, the reader's exception at its place -- and a consumer
that stops (break, exception) stops the reader, which closes its iterator in its own thread."""
import threading

import pytest
from hypothesis import given, settings, strategies as st

from kinetosis_ros.io.read_ahead import read_ahead


class Boom(Exception):
    pass


def _reader(items, fail_at, log):
    def make():
        log["thread"] = threading.current_thread()
        try:
            for i, item in enumerate(items):
                if i == fail_at:
                    raise Boom(f"at {i}")
                yield item
        finally:
            log["closed_in"] = threading.current_thread()
    return make


@given(items=st.lists(st.integers(), max_size=40),
       fail_at=st.one_of(st.none(), st.integers(0, 45)), depth=st.integers(1, 4))
@settings(max_examples=150, deadline=None)
def test_same_items_in_order_and_the_readers_error_at_its_place(items, fail_at, depth):
    log = {}
    got, raised = [], None
    try:
        for item in read_ahead(_reader(items, fail_at, log), depth=depth):
            got.append(item)
    except Boom as exc:
        raised = str(exc)
    fails = fail_at is not None and fail_at < len(items)
    assert got == (items[:fail_at] if fails else items)
    assert raised == (f"at {fail_at}" if fails else None)
    assert log["thread"] is not threading.main_thread()
    assert log["closed_in"] is log["thread"]


@pytest.mark.parametrize("how", ["break", "raise"])
def test_a_consumer_that_stops_stops_the_reader_and_it_closes_its_iterator(how):
    log = {}
    produced = []

    def make():
        log["thread"] = threading.current_thread()
        try:
            for i in range(10_000):
                produced.append(i)
                yield i
        finally:
            log["closed_in"] = threading.current_thread()

    stream = read_ahead(make, depth=2)
    with pytest.raises(Boom) if how == "raise" else _nothing():
        for item in stream:
            if item == 5:
                if how == "raise":
                    raise Boom("consumer")
                break
    stream.close()
    assert log["closed_in"] is log["thread"] is not threading.main_thread()
    assert len(produced) <= 5 + 1 + 2 + 1      # at most depth items ahead, then it stopped
    assert not any(t.name == "kinetosis-read-ahead" and t.is_alive()
                   for t in threading.enumerate())


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_bag_scored_in_one_thread_gives_the_same_bits(tmp_path, compression):
    """``ScoreOptions(threads=False)`` (what a fleet's workers use): no reading or prefetch
    thread runs, and the whole result is the threaded one's, bit for bit."""
    import dataclasses
    import json

    from kinetosis_ros.io.scoring import ScoreOptions, score_bag
    from kinetosis_ros.io.synthetic import SineMotion, rewrite_mcap, write_imu_bag

    bag = tmp_path / "flight"
    write_imu_bag(bag, 120, 100.0, SineMotion(pitch_amp_rad=0.08), chunk=2000)
    if compression == "zstd":
        (source,) = sorted(bag.glob("*.mcap"))
        rewrite_mcap(source, tmp_path / "flight.mcap", "zstd", chunk_size=64 * 1024,
                     library="test")
        bag = tmp_path / "flight.mcap"
    names = {"kinetosis-read-ahead", "mcap-chunk-prefetch"}
    seen = []

    def progress(messages, total):
        seen.append({t.name for t in threading.enumerate()} & names)

    options = ScoreOptions(chunk_size=1000)
    threaded = score_bag(bag, options, progress=progress)
    assert any(seen), "the threaded score ran no reading thread"
    seen.clear()
    alone = score_bag(bag, dataclasses.replace(options, threads=False), progress=progress)
    assert seen and not any(seen), f"threads ran: {seen}"
    assert json.dumps(alone.summary, sort_keys=True) == json.dumps(threaded.summary, sort_keys=True)
    for key, series in threaded.series.items():
        assert (series == alone.series[key]).all(), key
