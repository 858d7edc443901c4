"""Foxglove WebSocket server for raw ROS 2 CDR messages: both protocol generations.

* ``port`` (default 8765): foxglove-sdk's own server, subprotocol ``foxglove.sdk.v1`` (the
  current Foxglove app, foxglove_bridge >= 3).  Why the SDK and not a hand-written server: it
  is Foxglove's maintained implementation of the protocol (advertise/subscribe, per-client
  queues, message framing, time, status) in Rust, off the GIL; we only hand it bytes.
* ``compat_port`` (default ``port + 1``): a front for clients that offer only
  ``foxglove.websocket.v1`` (Lichtblick, every client built on ``@foxglove/ws-protocol``),
  which the SDK's server answers with HTTP 400.  The two subprotocols are the same protocol
  under two names (Foxglove's stated position; Lichtblick added the new name by adding the
  string), so the front does not speak the protocol itself: per client it opens one
  ``foxglove.sdk.v1`` connection to the SDK server and relays frames unchanged both ways.  It
  accepts both names, so one URL serves every client, but every byte passes through Python;
  that is why the SDK keeps its own port and the front gets a second one.

Channels carry the ROS 2 message definition (``ros2msg`` schema, full text with its
dependencies as ``gendeps`` writes it) and ``cdr`` payloads exactly as received, so the
Foxglove app decodes them untouched; log times are the messages' own header stamps.  Every
connection, on both ports, has Nagle's algorithm off, as foxglove_bridge's have: a frame leaves
when it is logged (:func:`set_tcp_nodelay`; asyncio does it for the front's sockets).

Nothing a client does slows the publisher: :meth:`FoxgloveView.publish` never blocks.  The SDK
keeps at most ``backlog`` messages per client and drops the oldest; the front keeps a bounded
queue per client as well, drops the oldest data frame when a client stalls and counts it
(``stats()["dropped_frames"]``), and never drops a control frame (a client whose control queue
overflows is disconnected, as the SDK does).

Nothing a client does delays the shutdown either: :meth:`FoxgloveView.close` returns within
its ``timeout_s`` (``CLOSE_TIMEOUT_S``).  Why that needs care: the SDK's ``stop()`` waits for
every client to take its close frame, which a client whose socket is full (it stopped reading)
never does, so it would wait for ever (a view node then hung on Ctrl-C).  ``stop()`` runs on a
daemon thread, and a client it still waits for at the deadline is cut off by the process exit;
the front aborts such a client's connection itself.  Both are counted
(``stats()["clients_cut_at_close"]``; the SDK's side as one, since it does not say how many).
"""
from __future__ import annotations

import asyncio
import collections
import os
import socket
import threading
from dataclasses import dataclass

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY_SUBPROTOCOL = "foxglove.websocket.v1"
DEFAULT_PORT = 8765
DEFAULT_BACKLOG = 1024
CLOSE_TIMEOUT_S = 1.0  # a node must stop within 2 s of SIGINT (nodes/lifecycle.py)


@dataclass(frozen=True)
class ChannelSpec:
    """A topic as advertised: name, ROS 2 type (``pkg/msg/Type``) and its definition text."""

    topic: str
    msgtype: str
    definition: str

    @property
    def stamped(self) -> bool:
        """True when the message starts with a stamp (a ``std_msgs/Header`` or a
        ``builtin_interfaces/Time``, e.g. ``rosgraph_msgs/Clock``): its log time is that stamp."""
        fields = [ln.split("#")[0].strip() for ln in self.definition.splitlines()]
        first = next((f for f in fields if f and "=" not in f), "")
        return first.split(" ")[0] in ("std_msgs/Header", "Header", "builtin_interfaces/Time")


def ros2msg_definition(msgtype, typestore=None) -> str:
    """Full ``ros2msg`` text of ``msgtype`` with its dependencies (rosbags' typestore)."""
    if typestore is None:
        from kinetosis_ros.io.ros_messages import default_typestore

        typestore = default_typestore()
    return typestore.generate_msgdef(msgtype, ros_version=2)[0]


def channel_specs(topics, typestore=None):
    """:class:`ChannelSpec` of ``{topic: msgtype}``."""
    return [ChannelSpec(t, m, ros2msg_definition(m, typestore)) for t, m in topics.items()]


def _stop_within(stop, timeout_s) -> bool:
    """Call ``stop()`` on a daemon thread; True when it returned within ``timeout_s``.

    foxglove-sdk's ``stop()`` releases the GIL while it waits for its clients, so the thread
    costs nothing if it never returns; the process exit ends it."""
    thread = threading.Thread(target=stop, name="foxglove-server-stop", daemon=True)
    thread.start()
    thread.join(timeout_s)
    return not thread.is_alive()


def set_tcp_nodelay(port: int) -> int:
    """Turn Nagle's algorithm off on this process's TCP connections accepted on ``port``;
    how many it turned off (the ones already off are not counted).

    Why: foxglove-sdk (0.30) leaves Nagle on for the connections its server accepts and offers
    no option.  With Linux's delayed ACKs a stream of small frames then stalls for up to 40 ms
    at a time: an IMU at 1 kHz reached the client with p99 15-17 ms, in stalls of 25-41 ms
    (bench ``view_ws``, 2026-12-17).  foxglove_bridge turns it off on every client socket for
    that reason.  The SDK does not hand out its sockets, so they are found by their local port
    among this process's descriptors (Linux's /proc/self/fd; elsewhere nothing is changed).
    """
    try:
        names = os.listdir("/proc/self/fd")
    except OSError:
        return 0
    turned_off = 0
    for name in names:
        try:
            if not os.readlink(f"/proc/self/fd/{name}").startswith("socket:"):
                continue
            dup = os.dup(int(name))
        except OSError:  # closed since the listing
            continue
        try:
            sock = socket.socket(fileno=dup)
        except OSError:
            os.close(dup)
            continue
        with sock:  # closes the duplicate only; the option belongs to the shared socket
            try:
                if (sock.family not in (socket.AF_INET, socket.AF_INET6)
                        or sock.type != socket.SOCK_STREAM or sock.getsockname()[1] != port):
                    continue
                sock.getpeername()  # an accepted connection, not the listening socket
                if not sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY):
                    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    turned_off += 1
            except OSError:
                continue
    return turned_off


class _SubscribeListener:
    """foxglove ServerListener: counts subscriptions, sets an event on the first, and turns
    Nagle off on the server's connections before the first data frame goes out."""

    def __init__(self):
        self.first_subscription = threading.Event()
        self.subscriptions = 0
        self.port = None  # the SDK server's port, once it listens
        self.nodelay_connections = 0

    def on_subscribe(self, client, channel):
        if self.port is not None:
            self.nodelay_connections += set_tcp_nodelay(self.port)
        self.subscriptions += 1
        self.first_subscription.set()

    def on_unsubscribe(self, client, channel):
        self.subscriptions = max(0, self.subscriptions - 1)


class FoxgloveView:
    """Serve raw CDR messages to Foxglove clients of both protocol generations.

    Parameters
    ----------
    channels : iterable of :class:`ChannelSpec` (more with :meth:`add_channel`)
    host : bind address; ``127.0.0.1`` keeps it on this machine, ``0.0.0.0`` opens it to the
        network (the flight-test network: anyone who reaches the port sees the data)
    port : SDK server port (0: any free port; see :attr:`port`)
    compat_port : ``foxglove.websocket.v1`` front; None = ``port + 1`` (any free port when
        ``port`` is 0), -1 = no front, 0 = any free port
    backlog : messages kept per client before the oldest is dropped (SDK and front)
    name : server name shown in the client
    """

    def __init__(self, channels=(), host="127.0.0.1", port=DEFAULT_PORT, compat_port=None,
                 backlog=DEFAULT_BACKLOG, name="kinetosis_ros"):
        import foxglove

        self._foxglove = foxglove
        self.context = foxglove.Context()
        self.listener = _SubscribeListener()
        self._channels = {}
        for spec in channels:
            self.add_channel(spec)
        self.server = foxglove.start_server(name=name, host=host, port=port,
                                            context=self.context, server_listener=self.listener,
                                            supported_encodings=["cdr"],
                                            message_backlog_size=backlog)
        self.listener.port = self.server.port
        self.host = host
        self.published = 0
        self.clients_cut_at_close = 0
        self.front = None
        if compat_port != -1:
            if compat_port is None:
                compat_port = 0 if port == 0 else self.server.port + 1
            front_port = compat_port
            try:
                self.front = LegacyFront(host, front_port, ("127.0.0.1", self.server.port),
                                         backlog)
            except BaseException:
                _stop_within(self.server.stop, CLOSE_TIMEOUT_S)
                raise

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def compat_port(self) -> int | None:
        return None if self.front is None else self.front.port

    def add_channel(self, spec: ChannelSpec):
        foxglove = self._foxglove
        schema = foxglove.Schema(name=spec.msgtype, encoding="ros2msg",
                                 data=spec.definition.encode("utf-8"))
        self._channels[spec.topic] = foxglove.Channel(spec.topic, schema=schema,
                                                      message_encoding="cdr",
                                                      context=self.context)

    @property
    def topics(self):
        return list(self._channels)

    def publish(self, topic, cdr: bytes, log_time_ns: int):
        """Send one CDR message to every subscribed client (never blocks)."""
        self._channels[topic].log(cdr, log_time=int(log_time_ns))
        self.published += 1

    def stats(self) -> dict:
        front = self.front.stats() if self.front else {"legacy_clients": 0, "dropped_frames": 0}
        return {"published": self.published, "subscriptions": self.listener.subscriptions,
                **front, "clients_cut_at_close": self.clients_cut_at_close}

    def close(self, timeout_s=CLOSE_TIMEOUT_S):
        """Stop both servers within ``timeout_s`` (half each); clients that did not take their
        close frame by then (stalled ones) are counted in ``stats()["clients_cut_at_close"]``."""
        if self.front is not None:
            self.clients_cut_at_close += self.front.close(timeout_s / 2)
        if not _stop_within(self.server.stop, timeout_s / 2):
            # The SDK unsubscribes every client before it waits and does not say which ones it
            # waits for: one at least.
            self.clients_cut_at_close += 1
        for channel in self._channels.values():
            channel.close()

    def cut_clients_message(self) -> str | None:
        """The one line for the user when :meth:`close` had to cut stalled clients off."""
        cut = self.clients_cut_at_close
        if not cut:
            return None
        return (f"{cut} client(s) had stopped reading and did not take the close within "
                f"{CLOSE_TIMEOUT_S:g} s: their connections were cut")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _ClientQueue:
    """Frames for one front client: control frames in order (bounded: overflow disconnects),
    data frames drop-oldest (bounded, counted)."""

    def __init__(self, backlog, on_drop):
        self.on_drop = on_drop
        self.control = collections.deque()
        self.data = collections.deque()
        self.backlog = backlog
        self.dropped = 0
        self.overflow = False
        self.ready = asyncio.Event()

    def put(self, frame):
        # Binary opcode 1 is message data; everything else (JSON ops, time, service replies)
        # is control-plane and must not be lost.
        if isinstance(frame, (bytes, bytearray)) and frame[:1] == b"\x01":
            if len(self.data) >= self.backlog:
                self.data.popleft()
                self.dropped += 1
                self.on_drop()
            self.data.append(frame)
        else:
            if len(self.control) >= self.backlog:
                self.overflow = True
            self.control.append(frame)
        self.ready.set()

    def pop(self):
        if self.control:
            return self.control.popleft()
        if self.data:
            return self.data.popleft()
        self.ready.clear()
        return None


class LegacyFront:
    """``foxglove.websocket.v1`` (and ``.sdk.v1``) clients relayed to the SDK server.

    Runs an asyncio loop in a daemon thread; :meth:`close` stops it and closes every client.
    """

    def __init__(self, host, port, upstream, backlog=DEFAULT_BACKLOG):
        self.upstream = f"ws://{upstream[0]}:{upstream[1]}"
        self.backlog = backlog
        self.clients = set()
        self.dropped = 0  # data frames dropped for stalled clients, all clients ever
        self.cut_at_close = 0  # clients that had not closed within the grace time of close()
        self._grace_s = CLOSE_TIMEOUT_S
        self._loop = asyncio.new_event_loop()
        self._started = threading.Event()
        self._error = None
        self._thread = threading.Thread(target=self._run, args=(host, port),
                                        name="foxglove-legacy-front", daemon=True)
        self._thread.start()
        self._started.wait(10)
        if self._error is not None:
            raise self._error

    def _run(self, host, port):
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve(host, port))
        except BaseException as exc:  # a bind error, reported to the constructor
            self._error = exc
            self._started.set()

    async def _serve(self, host, port):
        from websockets.asyncio.server import serve

        self._stop = asyncio.Event()
        async with serve(self._handle, host, port, max_size=None,
                         subprotocols=[LEGACY_SUBPROTOCOL, SDK_SUBPROTOCOL],
                         ping_interval=None) as server:
            self.port = next(iter(server.sockets)).getsockname()[1]
            self._started.set()
            await self._stop.wait()
            server.close()
            try:
                await asyncio.wait_for(server.wait_closed(), self._grace_s)
            except asyncio.TimeoutError:  # a stalled client cannot take its close frame
                stuck = list(server.connections)
                self.cut_at_close = len(stuck)
                for connection in stuck:
                    connection.transport.abort()
                await server.wait_closed()

    async def _handle(self, client):
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        if client.subprotocol is None:
            await client.close(1002, "offer subprotocol foxglove.websocket.v1 or foxglove.sdk.v1")
            return
        queue = _ClientQueue(self.backlog, self._count_drop)
        self.clients.add(queue)
        try:
            async with connect(self.upstream, subprotocols=[SDK_SUBPROTOCOL], max_size=None,
                               ping_interval=None) as upstream:
                tasks = [asyncio.ensure_future(self._down(upstream, queue)),
                         asyncio.ensure_future(self._send(client, queue)),
                         asyncio.ensure_future(self._up(client, upstream))]
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                for task in tasks:
                    task.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
        except (OSError, ConnectionClosed):
            pass
        finally:
            self.clients.discard(queue)
            await client.close()

    @staticmethod
    async def _down(upstream, queue):
        async for frame in upstream:  # never waits for the client: the queue absorbs it
            queue.put(frame)
            if queue.overflow:
                return

    @staticmethod
    async def _send(client, queue):
        while True:
            frame = queue.pop()
            if frame is None:
                await queue.ready.wait()
                continue
            await client.send(frame)

    @staticmethod
    async def _up(client, upstream):
        async for frame in client:
            await upstream.send(frame)

    def _count_drop(self):
        self.dropped += 1

    def stats(self) -> dict:
        return {"legacy_clients": len(self.clients), "dropped_frames": self.dropped}

    def close(self, timeout_s=CLOSE_TIMEOUT_S) -> int:
        """Stop within ``timeout_s``; the number of clients cut off because they did not take
        their close frame within 80 % of it."""
        self._grace_s = 0.8 * timeout_s
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)
        if self._thread.is_alive():  # still cutting them off: the process exit ends it
            return max(1, len(self.clients))
        return self.cut_at_close
