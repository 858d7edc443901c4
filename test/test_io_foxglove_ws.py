"""The Foxglove WebSocket view as the apps see it, both protocol generations.

* ``kinetosis view BAG`` (a subprocess, Ctrl-C to its process group) with a Python client
  (``websockets``) offering ``foxglove.sdk.v1`` on the SDK's port, and with Foxglove's official
  JS client (``@foxglove/ws-protocol`` + ``ws``, Node) offering ``foxglove.websocket.v1`` on the
  compat port: every topic of the recorder's bag advertised with its ros2msg definition and cdr
  encoding, the FMSS messages decode to the bag's own values stamp by stamp, log time = stamp.
* In-process :class:`FoxgloveView`: several clients of both kinds at once get every message;
  a client that stalls (never reads) neither slows the publisher nor the others, and its
  dropped frames are counted.

The JS test skips, saying why, when Node/npm are missing (``.ci/run`` installs the packages;
without them the test runs ``npm install`` in test/js itself).
"""
import asyncio
import base64
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from kinetosis_ros.io.foxglove_ws import (
    LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL, FoxgloveView, channel_specs, ros2msg_definition)
from kinetosis_ros.io.cdr import Vector3StampedCdr
from kinetosis_ros.io.ros_messages import default_typestore

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "graph_new_seed1_lockstep_60s"
JS_DIR = ROOT / "test" / "js"
FMSS = "/kinetosis/fmss/nonlinear"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"


def free_port_pair():
    """A port P with P+1 free too (the view's default compat port)."""
    import socket

    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            port = a.getsockname()[1]
            with socket.socket() as b:
                try:
                    b.bind(("127.0.0.1", port + 1))
                except OSError:
                    continue
        return port
    raise RuntimeError("no free port pair")


def bag_messages(topic):
    """{(sec, nanosec): vector x} and the topic table of the recorder's bag (rosbags, not ours)."""
    from rosbags.highlevel import AnyReader

    ts = default_typestore()
    want, topics = {}, {}
    with AnyReader([BAG], default_typestore=ts) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        for con, _, raw in reader.messages([c for c in reader.connections if c.topic == topic]):
            m = reader.deserialize(raw, con.msgtype)
            want[(m.header.stamp.sec, m.header.stamp.nanosec)] = (m.vector.x, m.vector.y, m.vector.z)
    return want, topics


@pytest.fixture(scope="module")
def recorded():
    return bag_messages(FMSS)


@pytest.fixture
def view_process():
    """``kinetosis view BAG --port P`` in its own process group; stopped with Ctrl-C."""
    procs = []

    def start(*extra):
        port = free_port_pair()
        proc = subprocess.Popen([sys.executable, "-m", "kinetosis_ros.cli.main", "view", str(BAG),
                                 "--port", str(port), *extra], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        procs.append(proc)
        return proc, port

    yield start
    for proc in procs:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def assert_channels(channels, topics):
    """Every bag topic advertised, cdr + ros2msg, with the full definition of its type."""
    assert set(channels) == set(topics)
    for topic, c in channels.items():
        assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg"), topic
        assert c["schemaName"] == topics[topic]
        assert c["schema"] == ros2msg_definition(topics[topic]), topic


def assert_equal_to_bag(messages, want):
    """Each (log time, CDR) decodes to the bag's values at the same stamp; log time = stamp."""
    ts = default_typestore()
    for log_ns, cdr in messages:
        m = ts.deserialize_cdr(cdr, VECTOR3_STAMPED)
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        assert key in want, key
        assert (m.vector.x, m.vector.y, m.vector.z) == want[key]
        assert log_ns == key[0] * 1_000_000_000 + key[1]
    stamps = [log for log, _ in messages]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)


async def sdk_client(port, topic, wanted, subprotocols=(SDK_SUBPROTOCOL,), timeout=40.0,
                     connect_tries=80, messages=None):
    """A Foxglove client: channels by topic and ``wanted`` (log_ns, cdr) of ``topic`` (appended
    to ``messages`` as they come, when given: the caller can watch the progress)."""
    import websockets

    for _ in range(connect_tries):
        try:
            ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=list(subprotocols),
                                          max_size=None)
            break
        except OSError:
            await asyncio.sleep(0.25)
    else:
        raise AssertionError(f"no server on port {port}")
    channels = {}
    messages = [] if messages is None else messages
    async with ws:
        negotiated = ws.subprotocol
        deadline = time.monotonic() + timeout
        while len(messages) < wanted:
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                doc = json.loads(frame)
                if doc["op"] == "advertise":
                    for c in doc["channels"]:
                        channels[c["topic"]] = c
                        if c["topic"] == topic:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": 1, "channelId": c["id"]}]}))
            elif frame[0] == 1:
                _, sub_id, log_ns = struct.unpack_from("<BIQ", frame)
                assert sub_id == 1
                messages.append((log_ns, bytes(frame[13:])))
    return negotiated, channels, messages


def test_view_bag_with_the_sdk_protocol_equals_the_recorded_bag(view_process, recorded):
    want, topics = recorded
    proc, port = view_process()
    negotiated, channels, messages = asyncio.run(
        sdk_client(port, FMSS, 300, subprotocols=(SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL)))
    assert negotiated == SDK_SUBPROTOCOL
    assert_channels(channels, topics)
    assert len(messages) == 300
    assert_equal_to_bag(messages, want)
    # the shipped Foxglove layout opens on it: every topic it plots is served, with its type
    from test_io_foxglove_layout import LAYOUT, TOPIC_TYPES, _paths

    layout = json.loads(LAYOUT.read_text())
    plotted = {re.match(r"/[^.\[{]+", path).group(0) for _, path in _paths(layout)}
    # (seat topics exist only in cabin runs; every topic of this graph bag is served)
    core = {"/imu", "/controls", "/diagnostics", FMSS, "/kinetosis/conflict/nonlinear"}
    assert core <= plotted and plotted & set(topics) <= set(channels)
    for topic in plotted & set(channels):
        assert channels[topic]["schemaName"] == TOPIC_TYPES[topic]
    # the replay waited for the subscriber: the client saw the flight from its first message
    assert messages[0][0] == min(k[0] * 1_000_000_000 + k[1] for k in want)


def test_view_refuses_a_taken_port_with_exit_2(view_process):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "view", str(BAG),
                               "--port", str(port), "--exit-at-end", "--no-wait"],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "cannot serve" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_view_help_documents_the_network_bind():
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "view", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    assert "0.0.0.0" in proc.stdout and "127.0.0.1" in proc.stdout and "example" in proc.stdout


def js_client_dir():
    """test/js with node_modules (installed here if .ci/run did not), or a skip reason."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("Node.js/npm not installed: the @foxglove/ws-protocol client test needs them")
    if not (JS_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        proc = subprocess.run(["npm", "install", "--no-audit", "--no-fund"], cwd=JS_DIR,
                              capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            pytest.skip(f"npm install of @foxglove/ws-protocol and ws failed: {proc.stderr[-300:]}")
    return JS_DIR


def test_view_bag_with_the_official_js_client_and_the_legacy_protocol(view_process, recorded):
    js = js_client_dir()
    want, topics = recorded
    proc, port = view_process()
    compat = port + 1
    out = None
    for _ in range(40):  # the server may still be starting
        run = subprocess.run(["node", str(js / "ws_client.mjs"), f"ws://127.0.0.1:{compat}", FMSS,
                              "250"], cwd=js, capture_output=True, text=True, timeout=60)
        if run.returncode == 0:
            out = run.stdout
            break
        time.sleep(0.5)
    assert out is not None, run.stderr
    events = [json.loads(line) for line in out.splitlines()]
    assert events[0] == {"event": "open", "protocol": LEGACY_SUBPROTOCOL}
    channels = {e["topic"]: e for e in events if e["event"] == "advertise"}
    assert_channels(channels, topics)
    messages = [(int(e["logTime"]), base64.b64decode(e["data"])) for e in events
                if e["event"] == "message"]
    assert len(messages) == 250 and {e["topic"] for e in events if e["event"] == "message"} == {FMSS}
    assert_equal_to_bag(messages, want)


# ---------------------------------------------------------------------------------------------
# in-process server: many clients, a stalled one
# ---------------------------------------------------------------------------------------------
def _stamped(i):
    return 1_000_000_000 + i * 10_000_000


def _stalled_client(port, subprotocol, topic):
    """A raw TCP client: WebSocket handshake, subscribe to ``topic``, then never reads again
    (a small receive buffer, so the server side backs up quickly)."""
    import socket

    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(30.0)  # the handshake and the advertise; a test never hangs on them
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {subprotocol}\r\n\r\n")
                 .encode())
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += _recv_some(sock, 4096)
    head, buf = buf.split(b"\r\n\r\n", 1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    while True:  # unmasked server text frames until the advertise
        while len(buf) < 2 or len(buf) < _frame_length(buf):
            buf += _recv_some(sock, 65536)
        n = _frame_length(buf)
        frame, buf = buf[:n], buf[n:]
        payload = frame[n - _payload_length(frame):]
        doc = json.loads(payload)
        if doc.get("op") == "advertise":
            cid = next(c["id"] for c in doc["channels"] if c["topic"] == topic)
            break
    text = json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]}).encode()
    mask = os.urandom(4)
    header = bytes([0x81, 0x80 | 126]) + struct.pack(">H", len(text)) if len(text) > 125 \
        else bytes([0x81, 0x80 | len(text)])
    sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(text)))
    return sock


def _recv_some(sock, n):
    data = sock.recv(n)
    if not data:  # the server closed the connection: fail, do not spin on empty reads
        raise AssertionError("the server closed the connection during the handshake")
    return data


def _payload_length(buf):
    n = buf[1] & 0x7F
    if n == 126:
        return struct.unpack(">H", buf[2:4])[0]
    if n == 127:
        return struct.unpack(">Q", buf[2:10])[0]
    return n


def _frame_length(buf):
    n = buf[1] & 0x7F
    if n == 126 and len(buf) < 4 or n == 127 and len(buf) < 10:
        return len(buf) + 1
    return (2 if n < 126 else 4 if n == 126 else 10) + _payload_length(buf)


def test_several_clients_get_everything_and_a_stalled_one_slows_nobody():
    """Two SDK and one legacy client read every message while a stalled client of each
    protocol subscribes and never reads: the publisher's time per message stays within 3x of
    the run without the stalled clients (same process), the front counts the frames it dropped
    for the stalled legacy client, and nothing is lost for the others."""
    n, big, backlog = 1500, 60_000, 256  # 60 kB messages: the stalled sockets' buffers fill quickly
    encoder = Vector3StampedCdr("base_link" + "x" * big)
    payloads = [encoder.encode(_stamped(i), float(i), 0.0, 0.0) for i in range(n)]

    async def keep_within_backlog(received, sent, deadline):
        # The readers must not fall a backlog behind (they would lose the oldest, by design):
        # on a loaded machine the publisher waits for them, never for the stalled clients.
        while min(len(r) for r in received) < sent - backlog // 2:
            assert time.monotonic() < deadline, [len(r) for r in received]
            await asyncio.sleep(0.005)

    async def scenario(view, stalled):
        received = [[], [], []]
        readers = [asyncio.ensure_future(sdk_client(view.port, FMSS, n, timeout=180.0,
                                                    messages=received[0])),
                   asyncio.ensure_future(sdk_client(view.port, FMSS, n, timeout=180.0,
                                                    messages=received[1])),
                   asyncio.ensure_future(sdk_client(view.compat_port, FMSS, n, timeout=180.0,
                                                    subprotocols=(LEGACY_SUBPROTOCOL,),
                                                    messages=received[2]))]
        deadline = time.monotonic() + 60.0
        while view.listener.subscriptions < 3 + len(stalled):
            assert time.monotonic() < deadline, f"{view.listener.subscriptions} subscriptions"
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)  # the front's upstream subscriptions are in place
        spent = 0.0
        for i, payload in enumerate(payloads):
            t0 = time.perf_counter()
            view.publish(FMSS, payload, _stamped(i))
            spent += time.perf_counter() - t0
            if i % 10 == 9:
                await asyncio.sleep(0.02)  # 10-message bursts: readers keep up, stalled do not
                await keep_within_backlog(received, i + 1, deadline + 150.0)
        return spent / n, await asyncio.gather(*readers)

    specs = channel_specs({FMSS: VECTOR3_STAMPED, "/imu": "sensor_msgs/msg/Imu"})
    timings = {}
    for stall in (False, True):
        with FoxgloveView(specs, port=0, compat_port=0, backlog=backlog) as view:
            stalled = []
            try:
                if stall:
                    stalled = [_stalled_client(view.port, SDK_SUBPROTOCOL, FMSS),
                               _stalled_client(view.compat_port, LEGACY_SUBPROTOCOL, FMSS)]
                per_msg, results = asyncio.run(scenario(view, stalled))
            finally:
                for sock in stalled:
                    sock.close()
            timings[stall] = per_msg
            for negotiated, channels, messages in results:
                assert set(channels) == {FMSS, "/imu"}
                assert [log for log, _ in messages] == [_stamped(i) for i in range(n)]
                assert messages[-1][1] == payloads[-1]
            assert {r[0] for r in results} == {SDK_SUBPROTOCOL, LEGACY_SUBPROTOCOL}
            dropped = view.stats()["dropped_frames"]
            if stall:
                assert dropped > 0, view.stats()
            else:
                assert dropped == 0
    assert timings[True] < 3.0 * timings[False] + 50e-6, timings


def test_close_cuts_stalled_clients_off_within_its_timeout():
    """A client that stopped reading cannot take its close frame once its socket is full:
    foxglove-sdk's stop() would wait for it for ever (a view node then hangs on Ctrl-C).
    close() returns within its timeout and counts the stalled clients it cut off, one per
    protocol; a client that reads is closed normally and gets everything first."""
    import threading

    n = 400
    payload = Vector3StampedCdr("base_link" + "x" * 60_000).encode(_stamped(0), 0.0, 0.0, 0.0)
    view = FoxgloveView(channel_specs({FMSS: VECTOR3_STAMPED}), port=0, compat_port=0,
                        backlog=n)
    stalled = [_stalled_client(view.port, SDK_SUBPROTOCOL, FMSS),
               _stalled_client(view.compat_port, LEGACY_SUBPROTOCOL, FMSS)]
    try:
        async def publish_to_a_reader():
            reader = asyncio.ensure_future(sdk_client(view.port, FMSS, n, timeout=120.0))
            while view.listener.subscriptions < 3:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.3)  # the front's upstream subscription is in place
            for i in range(n):  # 24 MB for each stalled client: far beyond its socket buffers
                view.publish(FMSS, payload, _stamped(i))
                if i % 10 == 9:
                    await asyncio.sleep(0.01)
            return await reader

        _, _, messages = asyncio.run(publish_to_a_reader())
        assert len(messages) == n
        closing = threading.Thread(target=view.close, daemon=True)
        t0 = time.monotonic()
        closing.start()
        closing.join(30.0)
        took = time.monotonic() - t0
        assert not closing.is_alive(), "close() still waits for the stalled clients after 30 s"
        assert took < 2.0, took
        assert view.stats()["clients_cut_at_close"] >= 2, view.stats()
    finally:
        for sock in stalled:
            sock.close()


def _tcp_nodelay_by_local_port(port):
    """TCP_NODELAY of this process's connected TCP sockets whose local port is ``port``."""
    import socket

    found = []
    for name in os.listdir("/proc/self/fd"):
        try:
            sock = socket.fromfd(int(name), socket.AF_INET, socket.SOCK_STREAM)
        except OSError:
            continue
        with sock:
            try:
                if sock.getsockname()[1] == port and sock.getpeername():
                    found.append(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            except (OSError, IndexError, TypeError):
                continue
    return found


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs Linux's /proc/self/fd")
def test_every_served_connection_has_nagle_off():
    """foxglove-sdk's server leaves Nagle's algorithm on; with delayed ACKs that held 1 kHz IMU
    frames back up to 40 ms (bench view_ws). Once a client of each protocol has subscribed,
    every connection the view accepted, on the SDK's port (the direct client's and the front's
    upstream) and on the front's, sends without delay, and the frames still arrive in full."""
    n = 20
    payloads = [Vector3StampedCdr("base_link").encode(_stamped(i), float(i), 0.0, 0.0)
                for i in range(n)]

    async def scenario(view):
        readers = [asyncio.ensure_future(sdk_client(view.port, FMSS, n, timeout=60.0)),
                   asyncio.ensure_future(sdk_client(view.compat_port, FMSS, n, timeout=60.0,
                                                    subprotocols=(LEGACY_SUBPROTOCOL,)))]
        deadline = time.monotonic() + 60.0
        while view.listener.subscriptions < 2:
            assert time.monotonic() < deadline, f"{view.listener.subscriptions} subscriptions"
            await asyncio.sleep(0.05)
        options = {"sdk": _tcp_nodelay_by_local_port(view.port),
                   "front": _tcp_nodelay_by_local_port(view.compat_port)}
        await asyncio.sleep(0.3)  # the front's upstream subscription is in place
        for i, payload in enumerate(payloads):
            view.publish(FMSS, payload, _stamped(i))
        return options, await asyncio.gather(*readers)

    with FoxgloveView(channel_specs({FMSS: VECTOR3_STAMPED}), port=0, compat_port=0) as view:
        options, results = asyncio.run(scenario(view))
        turned_off = view.listener.nodelay_connections
    assert len(options["sdk"]) == 2 and len(options["front"]) == 1, options
    assert all(options["sdk"]) and all(options["front"]), options
    assert turned_off == 2, turned_off  # the SDK's two; asyncio had set the front's
    for _, _, messages in results:
        assert [log for log, _ in messages] == [_stamped(i) for i in range(n)]
