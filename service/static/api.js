// The HTTP API as the page uses it: every /v1 call adds the X-API-Key header when a key is
// set; progress is read from /events with fetch (EventSource cannot send headers).

export const $ = (id) => document.getElementById(id);

const urls = {};

function headers(extra) {
  const h = Object.assign({}, extra || {});
  const key = $("api-key").value.trim();
  if (key) h["X-API-Key"] = key;
  return h;
}

export async function api(path, options) {
  const opts = Object.assign({}, options || {});
  opts.headers = headers(opts.headers);
  return fetch(path, opts);
}

export async function apiJson(path, options) {
  const r = await api(path, options);
  const body = await r.json().catch(() => ({ detail: r.status + " " + r.statusText }));
  return { status: r.status, body };
}

// An object URL under a name, the previous one of that name freed.
export function nameUrl(name, blob) {
  if (urls[name]) URL.revokeObjectURL(urls[name]);
  urls[name] = URL.createObjectURL(blob);
  return urls[name];
}

// A picture (or any blob) fetched with the key, as an object URL under a name.
export async function blobUrl(name, path) {
  const r = await api(path);
  if (!r.ok) throw new Error(path + ": " + r.status);
  return nameUrl(name, await r.blob());
}

// Server-sent events over fetch: calls onEvent(name, data) per event until the stream ends.
export async function followEvents(path, onEvent, signal) {
  const r = await api(path, { signal, headers: { Accept: "text/event-stream" } });
  if (!r.ok) throw new Error("events: " + r.status);
  const reader = r.body.getReader();
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer = (buffer + decoder.decode(value, { stream: true })).replace(/\r\n/g, "\n");
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      let name = "message", data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event:")) name = line.slice(6).trim();
        else if (line.startsWith("data:")) data += line.slice(5).trim();
      }
      if (data) onEvent(name, JSON.parse(data));
    }
  }
}
