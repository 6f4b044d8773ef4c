// Usage: node foxglove_teleop.mjs URL SPEED TURN SECONDS RATE -> one JSON line.
// What Foxglove's Teleop panel does on a JSON server, through Foxglove's own client library: advertise a client
// channel (geometry_msgs/Twist, json) and publish Twist messages at RATE Hz for SECONDS; then disconnect
// without unadvertising (a closed app, a lost network: the dead-man rule must stop the robot).
import pkg from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = pkg;
const [url, speed, turn, seconds, rate] = [process.argv[2], Number(process.argv[3]), Number(process.argv[4]),
  Number(process.argv[5]), Number(process.argv[6])];
const out = { capabilities: [], channel: null, sent: 0, statuses: [], errors: [], first_sent_ms: null, last_sent_ms: null };
const ws = new WebSocket(url, ["foxglove.sdk.v1", "foxglove.websocket.v1"]);
const client = new FoxgloveClient({ ws });
client.on("error", (e) => out.errors.push(String(e && e.message ? e.message : e)));
client.on("status", (s) => out.statuses.push(s.message));
client.on("serverInfo", (info) => {
  out.capabilities = info.capabilities;
  if (!info.capabilities.includes("clientPublish")) { finish(); return; }
  const id = client.advertise({ topic: "/cmd_vel", encoding: "json", schemaName: "geometry_msgs/Twist" });
  out.channel = id;
  const message = new TextEncoder().encode(JSON.stringify(
    { linear: { x: speed, y: 0, z: 0 }, angular: { x: 0, y: 0, z: turn } }));
  const started = Date.now();
  const timer = setInterval(() => {
    client.sendMessage(id, message);
    out.sent += 1;
    out.first_sent_ms = out.first_sent_ms ?? Date.now();
    out.last_sent_ms = Date.now();
    if (Date.now() - started >= seconds * 1000) { clearInterval(timer); finish(); }
  }, 1000 / rate);
});
function finish() {
  setTimeout(() => { ws.terminate(); console.log(JSON.stringify(out)); process.exit(0); }, 100);
}
