// Usage: node foxglove_subscribe.mjs URL TOPIC SECONDS -> one JSON line: what Foxglove's own client library saw.
// @foxglove/ws-protocol is CommonJS; it needs a WebSocket implementation (ws) offering the SDK's subprotocol.
import pkg from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = pkg;
const [url, topic, seconds] = [process.argv[2], process.argv[3], Number(process.argv[4])];
const out = { protocol: null, serverName: null, capabilities: [], channel: null, messages: 0, ks: [], errors: [] };
const ws = new WebSocket(url, ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
const client = new FoxgloveClient({ ws });
let sub = null;
ws.on("open", () => { out.protocol = ws.protocol; });
client.on("serverInfo", (info) => { out.serverName = info.name; out.capabilities = info.capabilities; });
client.on("advertise", (channels) => {
  const ch = channels.find((c) => c.topic === topic);
  if (ch && sub === null) {
    out.channel = { topic: ch.topic, encoding: ch.encoding, schemaName: ch.schemaName };
    sub = client.subscribe(ch.id);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  if (subscriptionId !== sub) return;
  out.messages += 1;
  out.ks.push(JSON.parse(new TextDecoder().decode(data)).k);
});
client.on("error", (e) => out.errors.push(String(e && e.message ? e.message : e)));
setTimeout(() => { client.close(); console.log(JSON.stringify(out)); process.exit(0); }, seconds * 1000);
