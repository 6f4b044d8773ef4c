// EMERGENCY STOP (the button and Escape): a plain script of its own, loaded before anything else, so that it
// works whatever else on the page fails to load or run.  It tells the page what the service answered
// (an "estop" event on document) and shows a failure itself.
(function () {
  function stop() {
    const headers = { "content-type": "application/json" };
    const token = sessionStorage.getItem("nxt-balance-token");
    if (token) headers.authorization = `Bearer ${token}`;
    return fetch("/api/estop", { method: "POST", headers, body: "{}" })
      .then((res) => (res.ok ? res.json() : Promise.reject(new Error(`the service answered ${res.status}`))))
      .then((out) => document.dispatchEvent(new CustomEvent("estop", { detail: out })))
      .catch((e) => {
        const el = document.getElementById("error");
        if (el) { el.textContent = `EMERGENCY STOP failed: ${e.message}. Switch the brick off.`; el.hidden = false; }
      });
  }
  function wire() {
    document.getElementById("estop").onclick = stop;
    document.addEventListener("keydown", (e) => { if (e.key === "Escape") stop(); });
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", wire);
  else wire();
})();
