// Reads a .ulg with @foxglove/ulog (Foxglove Studio's PX4 ULog reader, npm) and checks it
// against what the writer was asked to log (canopy-ulog-synth --expect JSON):
//   node foxglove_check.cjs MODULE_DIR FILE EXPECT.json [--partial]
// header and definitions parse; every topic present with its field names (padding aside);
// message counts within 2 % of rate x duration (--partial: the file was cut short, so only
// counts <= expected + 2 % and at least one message each); timestamps strictly increasing per
// topic; start parameters equal the expected values. Prints one line per failed check.
// A topic may say how its count is checked ("count"): "rate" (default: rate x seconds),
// "span" (rate x the time between its own first and last sample: a topic that starts late) or
// "at_most" (a topic published on change: no more than rate x seconds).
"use strict";
const path = require("path");
const fs = require("fs");
const [moduleDir, file, expectPath, flag] = process.argv.slice(2);
const partial = flag === "--partial";
const { ULog } = require(path.join(moduleDir, "node_modules/@foxglove/ulog"));
const { FileReader } = require(path.join(moduleDir, "node_modules/@foxglove/ulog/node.js"));

const RATE_TOLERANCE = 0.02;
const MSG_DATA = 0x44; // 'D'
const MSG_PARAM = 0x50; // 'P'

async function main() {
  const expect = JSON.parse(fs.readFileSync(expectPath, "utf8"));
  const failures = [];
  const fail = (m) => failures.push(m);
  const ulog = new ULog(new FileReader(file));
  await ulog.open();
  const h = ulog.header;
  if (!h || h.version !== 1) fail(`header: version ${h && h.version}, want 1`);
  if (!h.flagBits) fail("header: no FLAG_BITS message");

  const byName = new Map();
  for (const [id, sub] of ulog.subscriptions) byName.set(sub.name, id);
  const counts = ulog.dataMessageCounts();
  // First and last timestamp per msg_id, for "span" topics (read in file order below).
  const span = new Map();
  for await (const msg of ulog.readMessages()) {
    if (msg.type !== MSG_DATA) continue;
    const ts = Number(msg.value.timestamp);
    const s = span.get(msg.msgId);
    if (s === undefined) span.set(msg.msgId, [ts, ts]); else s[1] = ts;
  }
  for (const [name, want] of Object.entries(expect.topics)) {
    const def = h.definitions.get(name);
    if (!def) { fail(`${name}: no FORMAT definition`); continue; }
    const fields = def.fields.map((f) => f.name).filter((n) => !n.startsWith("_padding"));
    if (fields.join(",") !== want.fields.join(",")) fail(`${name}: fields ${fields} want ${want.fields}`);
    if (!byName.has(name)) { fail(`${name}: not subscribed (no ADD_LOGGED_MSG)`); continue; }
    const n = counts.get(byName.get(name)) || 0;
    const mode = want.count || "rate";
    if (mode === "at_most") {
      if (n > want.rate_hz * expect.seconds * (1 + RATE_TOLERANCE)) fail(`${name}: ${n} messages, want at most ${want.rate_hz * expect.seconds}`);
      continue;
    }
    let seconds = expect.seconds;
    if (mode === "span") {
      const s = span.get(byName.get(name));
      if (!s) { fail(`${name}: no messages`); continue; }
      seconds = (s[1] - s[0]) / 1e6;
    }
    const expected = mode === "span" ? want.rate_hz * seconds + 1 : want.rate_hz * seconds;
    const rel = Math.abs(n - expected) / expected;
    if (partial) {
      if (n < 1 || n > expected * (1 + RATE_TOLERANCE)) fail(`${name}: ${n} messages, want 1..${expected}`);
    } else if (rel > RATE_TOLERANCE) {
      fail(`${name}: ${n} messages, want ${expected} (${want.rate_hz} Hz x ${seconds} s) within 2 %`);
    }
  }
  for (const [name, want] of Object.entries(expect.params)) {
    const got = h.parameters.get(name);
    if (!got) { fail(`parameter ${name}: missing`); continue; }
    if (Math.abs(got.value - want) > 1e-6 * Math.max(1, Math.abs(want)))
      fail(`parameter ${name}: ${got.value}, want ${want}`);
  }
  // Timestamps per topic, read back in file order (not the index's sorted order).
  const last = new Map();
  let data = 0, backwards = 0, paramChanges = 0;
  for await (const msg of ulog.readMessages()) {
    if (msg.type === MSG_PARAM) paramChanges++;
    if (msg.type !== MSG_DATA) continue;
    data++;
    const ts = msg.value.timestamp;
    const prev = last.get(msg.msgId);
    if (prev !== undefined && ts <= prev) {
      if (backwards++ < 3) fail(`msg_id ${msg.msgId}: timestamp ${ts} after ${prev}`);
    }
    last.set(msg.msgId, ts);
  }
  if (data === 0) fail("no DATA messages read");
  const total = [...counts.values()].reduce((a, b) => a + b, 0);
  if (data !== total) fail(`read ${data} DATA messages, index counted ${total}`);
  console.log(`foxglove: ${path.basename(file)}: ${ulog.subscriptions.size} topics, ${data} data messages, ` +
              `${h.parameters.size} parameters, ${paramChanges} parameter changes, ${ulog.logCount()} log strings`);
  for (const f of failures) console.log(`FAIL ${f}`);
  process.exit(failures.length === 0 ? 0 : 1);
}
main().catch((e) => { console.log(`FAIL @foxglove/ulog could not read ${file}: ${e.message}`); process.exit(1); });
