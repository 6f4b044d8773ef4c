// The live stream (/ws/telemetry): samples, the shadow model, events, status, controller changes.
import { askToken } from "./token.js";
import { state } from "./state.js";

let ws;
let handlers = {};

// reconnects (a second later) whenever the stream closes; ``on`` maps each message type to its handler, and
// ``on.open`` / ``on.close`` are told of the connection (a reconnect reloads what the page may have missed)
export function connect(on) {
  handlers = on || handlers;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws/telemetry`);
  ws.onopen = () => {
    if (state.token) ws.send(JSON.stringify({ type: "auth", token: state.token }));
    state.connected = true; handlers.open();
  };
  ws.onclose = (ev) => {
    state.connected = false; handlers.close();
    if (ev.code === 1008 && state.tokenRequired) askToken("The token was not accepted for the live stream.");
    setTimeout(() => connect(), 1000);
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    const handle = handlers[msg.type];
    if (handle) handle(msg);
  };
}

export function reconnect() { if (ws) ws.close(); }
