// What the page knows of the service, shared by every section.
export const state = {
  connected: false, run: null, lastEnd: null, plant: null, available: null, controller: null, timing: null,
  token: sessionStorage.getItem("nxt-balance-token"), tokenRequired: false,
};
