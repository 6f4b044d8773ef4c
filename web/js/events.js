// Between the dashboard's sections: a section that changed what the page shows says so here, and the section
// that draws it listens (main.js wires them), so that no two sections import each other.
const listeners = new Map();

export function on(name, handler) {
  if (!listeners.has(name)) listeners.set(name, []);
  listeners.get(name).push(handler);
}

export function emit(name, detail) {
  for (const handler of listeners.get(name) || []) handler(detail);
}
