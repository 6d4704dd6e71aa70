// Foxglove WebSocket client for the live view tests, built only from Foxglove's own packages:
// @foxglove/ws-protocol (protocol), @foxglove/rosmsg (ros2msg schema parser) and
// @foxglove/rosmsg2-serialization (CDR reader), over the `ws` WebSocket implementation.
//
//   node client.mjs URL --topics /a,/b:3 [--count N] [--timeout S]    decode N (or :3) messages per topic
//   node client.mjs URL --all --stall S [--stall-after /clock] [--timeout S]
//                                  subscribe to everything, read nothing for S s (from the first /clock message)
//
// Prints one JSON object on stdout: per topic, the schema name, the count and a digest of the
// first and last decoded message (arrays reduced to their length and first values).
import wsProtocol from "@foxglove/ws-protocol";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const args = process.argv.slice(2);
const url = args[0];
const opt = (name, fallback) => {
  const i = args.indexOf(name);
  return i >= 0 ? args[i + 1] : fallback;
};
const all = args.includes("--all");
const count = Number(opt("--count", "1"));
const wanted = {}; // topic -> messages to decode
for (const item of all ? [] : (opt("--topics", "") || "").split(",").filter(Boolean)) {
  const [topic, n] = item.split(":");
  wanted[topic] = n ? Number(n) : count;
}
const topics = Object.keys(wanted);
const timeoutS = Number(opt("--timeout", "60"));
const stallS = Number(opt("--stall", "0"));
const stallAfter = opt("--stall-after", "");

function digest(value, depth = 0) {
  if (value instanceof Uint8Array || value instanceof Int8Array || ArrayBuffer.isView(value)) {
    return { length: value.length, head: Array.from(value.slice(0, 8)), sum: Array.from(value).reduce((a, b) => a + Number(b), 0) };
  }
  if (Array.isArray(value)) {
    return { length: value.length, head: value.slice(0, 3).map((v) => digest(v, depth + 1)) };
  }
  if (typeof value === "bigint") return Number(value);
  if (value && typeof value === "object") {
    const out = {};
    for (const [k, v] of Object.entries(value)) out[k] = digest(v, depth + 1);
    return out;
  }
  return value;
}

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const result = { advertised: {}, topics: {}, errors: [], stalled_s: 0 };
const channels = new Map(); // channel id -> {topic, reader}
const subs = new Map(); // subscription id -> channel id
let stalled = false;

function done() {
  process.stdout.write(JSON.stringify(result) + "\n");
  try { client.close(); } catch (e) { /* closing */ }
  process.exit(0);
}

function complete() {
  if (all) return false;
  return topics.length > 0 && topics.every((t) => (result.topics[t]?.count ?? 0) >= wanted[t]);
}

function stall() {
  if (!all || stallS <= 0 || stalled) return;
  stalled = true;
  // Read nothing: stop taking bytes off the TCP socket, so the server's sends back up.
  ws._socket.pause();
  const start = Date.now();
  setTimeout(() => {
    result.stalled_s = (Date.now() - start) / 1000;
    ws._socket.resume();
    setTimeout(done, 2000);
  }, stallS * 1000);
}

client.on("error", (e) => result.errors.push(String(e?.message ?? e)));
// foxglove-sdk 0.30 can advertise a channel a moment before it accepts subscriptions to it
// ("Unknown channel ID: N" to a client that subscribes at once): subscribe again, a few times.
const retries = new Map();
client.on("status", (status) => {
  const match = /Unknown channel ID: (\d+)/.exec(status.message ?? "");
  if (!match) return;
  const id = Number(match[1]);
  const tries = (retries.get(id) ?? 0) + 1;
  retries.set(id, tries);
  if (!channels.has(id) || tries > 5) {
    result.errors.push(`status: ${status.message}`);
    return;
  }
  result.resubscribed = (result.resubscribed ?? 0) + 1;
  setTimeout(() => subs.set(client.subscribe(id), id), 200 * tries);
});
client.on("close", () => { result.errors.push("closed"); done(); });
client.on("advertise", (list) => {
  for (const ch of list) {
    result.advertised[ch.topic] = { encoding: ch.encoding, schemaName: ch.schemaName, schemaEncoding: ch.schemaEncoding };
    if (!(all || topics.includes(ch.topic))) continue;
    try {
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      channels.set(ch.id, { topic: ch.topic, reader, schemaName: ch.schemaName });
      subs.set(client.subscribe(ch.id), ch.id);
    } catch (e) {
      result.errors.push(`${ch.topic}: ${e.message}`);
    }
  }
  if (!stallAfter && Object.keys(result.advertised).length > 0) stall();
});
client.on("message", ({ subscriptionId, receiveTime, data }) => {
  const channelId = subs.get(subscriptionId);
  const ch = channels.get(channelId);
  if (!ch) return;
  const entry = (result.topics[ch.topic] ??= { schemaName: ch.schemaName, count: 0, first: null, last: null });
  entry.count += 1;
  if (stallAfter && ch.topic === stallAfter) stall();
  // --all only counts after the first message of a topic (decoding everything would make it slow twice over)
  if (entry.count <= (all ? 1 : wanted[ch.topic])) {
    try {
      const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      const msg = ch.reader.readMessage(bytes);
      if (entry.count === 1) entry.first = digest(msg);
      entry.last = digest(msg);
    } catch (e) {
      result.errors.push(`${ch.topic}: decode: ${e.message}`);
    }
  }
  if (complete()) done();
});
setTimeout(() => { result.errors.push("timeout"); done(); }, timeoutS * 1000);
