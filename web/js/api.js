// The REST API and its errors: every request goes through api(), every refusal is shown plainly.
import { askToken } from "./token.js";
import { state } from "./state.js";
import { $ } from "./util.js";

export function describeError(status, body) {
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((d) => `${(d.loc || []).filter((x) => x !== "body").join(".") || "request"}: ${d.msg}`).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  return `the service answered ${status}`;
}


export function showError(text) {
  const el = $("error");
  el.textContent = text;
  el.hidden = false;
  clearTimeout(showError.timer);
  showError.timer = setTimeout(() => { el.hidden = true; }, 8000);
}


export async function api(method, path, body) {
  const headers = {};
  // always JSON: the service refuses state changes of any other type (a cross-site form could send those)
  if (method !== "GET") headers["content-type"] = "application/json";
  if (state.token) headers.authorization = `Bearer ${state.token}`;
  let res;
  try {
    res = await fetch(path, { method, headers, body: method === "GET" ? undefined : JSON.stringify(body || {}) });
  } catch (e) {
    showError(`Cannot reach the service (${e.message}).`);
    throw e;
  }
  if (res.status === 401) {
    askToken(state.token ? "The token was not accepted. Check NXT_BALANCE_TOKEN and enter it again." : "");
    throw new Error("a token is required");
  }
  const type = res.headers.get("content-type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) {
    const msg = describeError(res.status, data);
    showError(`${method} ${path} failed: ${msg}`);
    throw new Error(msg);
  }
  return data;
}
