// The access token of a service bound beyond loopback: asked once, kept for the tab.
import { state } from "./state.js";
import { $ } from "./util.js";

let onToken = () => {};
// who to tell when the user gave a token (the stream reconnects, the page reloads its data)
export function whenTokenChanges(fn) { onToken = fn; }

export function askToken(message) {
  state.tokenRequired = true;
  $("token-form").hidden = false;
  $("token-message").textContent = message;
  $("token").focus();
}


export function submitToken(ev) {
  ev.preventDefault();
  state.token = $("token").value.trim();
  sessionStorage.setItem("nxt-balance-token", state.token);
  $("token-form").hidden = true;
  $("token-message").textContent = "";
  onToken();
}
