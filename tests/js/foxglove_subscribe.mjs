// Usage: node foxglove_subscribe.mjs URL TOPIC MAX_SECONDS
//   prints "ready" once the server has taken the subscription; reads a sample number K on stdin; once it has seen
//   sample K (or after MAX_SECONDS at the most) prints one JSON line: what Foxglove's own client library saw.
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
    // the server reads a client's messages in order: its answer to this request says it has the subscription
    client.getParameters([], "after-subscribe");
  }
});
client.on("parameterValues", ({ id }) => { if (id === "after-subscribe") console.log("ready"); });
let last = null;                              // the sample to wait for, once the caller has said it
const seenLast = () => last !== null && out.ks.length > 0 && out.ks[out.ks.length - 1] >= last;
client.on("message", ({ subscriptionId, data }) => {
  if (subscriptionId !== sub) return;
  out.messages += 1;
  out.ks.push(JSON.parse(new TextDecoder().decode(data)).k);
  if (seenLast()) finish();
});
client.on("error", (e) => out.errors.push(String(e && e.message ? e.message : e)));
function finish() { client.close(); console.log(JSON.stringify(out)); process.exit(0); }
process.stdin.setEncoding("utf8");
process.stdin.on("data", (text) => { last = Number(text.trim()); if (seenLast()) finish(); });
setTimeout(finish, seconds * 1000);
