// The configuration in words: each dotted key's title and unit as the config models declare
// them, and choice values as the viewer shows them (GET /api/labels). The header's switch
// "Show config keys" shows the keys instead, with the inputs that take them, for researchers.

const KEYS_SWITCH = "swarmlab-show-keys";
let labels = { keys: {}, words: {} };

export async function loadLabels(api) {
  labels = await api("/api/labels").catch(() => labels);
}

export const showKeys = () => localStorage.getItem(KEYS_SWITCH) === "1";
export const setShowKeys = (on) => localStorage.setItem(KEYS_SWITCH, on ? "1" : "");

// "random_forest" as "Random forest"; "order.mean" as "Order mean".
export function humanise(name) {
  const words = String(name ?? "").replace(/[_.]+/g, " ").trim();
  return words.charAt(0).toUpperCase() + words.slice(1);
}

// A name that may be an identifier (a study titled by its preset, "paper_vasarhelyi") in words.
export const named = (text) => (!showKeys() && /^[a-z][a-z0-9_]*$/.test(text) ? humanise(text) : text);

// A choice value (an algorithm, a drone model, a sampler...) in words, or as it is with the keys.
export const word = (value) => (showKeys() ? String(value) : labels.words[value] || humanise(value));

// A config key's title ("Reference speed"), or the key itself with the keys.
export function title(key) {
  if (showKeys()) return key;
  return labels.keys[key]?.title || humanise(key.split(".").pop());
}

export const unit = (key) => labels.keys[key]?.unit || "";

// A key's title with its unit: "Reference speed [m/s]".
export function titleUnit(key) {
  const u = unit(key);
  return u && !showKeys() ? `${title(key)} [${u}]` : title(key);
}

// A setting: "Duration 30 s", "Flocking algorithm Olfati-Saber"; with the keys "sim.end_time=30".
export function setting(key, value) {
  if (showKeys()) return `${key}=${JSON.stringify(value)}`;
  const number = (v) => (typeof v === "number" ? +v.toPrecision(6) : v);
  const measured = (text) => (unit(key) ? `${text} ${unit(key)}` : text);
  let text;
  if (typeof value === "boolean") text = value ? "on" : "off";
  else if (value === null) text = "off";
  else if (typeof value === "number") text = measured(number(value));
  else if (typeof value === "string") text = word(value);
  else if (Array.isArray(value)) text = measured(value.map(number).join(", "));
  else text = JSON.stringify(value);
  return `${title(key)} ${text}`;
}
