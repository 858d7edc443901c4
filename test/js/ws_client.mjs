// Official Foxglove client (@foxglove/ws-protocol over the `ws` package), subprotocol
// foxglove.websocket.v1 as Lichtblick offers it.  Connects to argv[2], prints one JSON line
// per advertised channel, subscribes to argv[3], prints one JSON line per message
// ({topic, logTime, data: base64 CDR}) until argv[4] messages arrived, then exits 0.
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";
const { FoxgloveClient } = wsProtocol;

const [url, topic, wanted] = [process.argv[2], process.argv[3], Number(process.argv[4] || 100)];
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const timer = setTimeout(() => { console.error("timeout"); process.exit(3); }, 30000);
let got = 0;
const subs = new Map();
ws.on("open", () => console.log(JSON.stringify({ event: "open", protocol: ws.protocol })));
client.on("error", (e) => { console.error(String(e)); process.exit(2); });
client.on("advertise", (channels) => {
  for (const c of channels) {
    console.log(JSON.stringify({ event: "advertise", topic: c.topic, encoding: c.encoding,
      schemaName: c.schemaName, schemaEncoding: c.schemaEncoding, schema: c.schema }));
    if (c.topic === topic) subs.set(client.subscribe(c.id), c.topic);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const bytes = Buffer.from(data.buffer, data.byteOffset, data.byteLength);
  console.log(JSON.stringify({ event: "message", topic: subs.get(subscriptionId),
    logTime: timestamp.toString(), data: bytes.toString("base64") }));
  if (++got >= wanted) { clearTimeout(timer); client.close(); process.exit(0); }
});
