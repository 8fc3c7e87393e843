// Reads a .ulg with @foxglove/ulog (Foxglove Studio's PX4 ULog reader, npm) and checks it
// against what the writer was asked to log (canopy-ulog-synth --expect JSON):
//   node foxglove_check.cjs MODULE_DIR FILE EXPECT.json [--partial]
// header and definitions parse; every topic present with its field names (padding aside);
// message counts within 2 % of rate x duration (--partial: the file was cut short, so only
// counts <= expected + 2 % and at least one message each); timestamps strictly increasing per
// topic; start parameters equal the expected values. Prints one line per failed check.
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
  for (const [name, want] of Object.entries(expect.topics)) {
    const def = h.definitions.get(name);
    if (!def) { fail(`${name}: no FORMAT definition`); continue; }
    const fields = def.fields.map((f) => f.name).filter((n) => !n.startsWith("_padding"));
    if (fields.join(",") !== want.fields.join(",")) fail(`${name}: fields ${fields} want ${want.fields}`);
    if (!byName.has(name)) { fail(`${name}: not subscribed (no ADD_LOGGED_MSG)`); continue; }
    const n = counts.get(byName.get(name)) || 0;
    const expected = want.rate_hz * expect.seconds;
    const rel = Math.abs(n - expected) / expected;
    if (partial) {
      if (n < 1 || n > expected * (1 + RATE_TOLERANCE)) fail(`${name}: ${n} messages, want 1..${expected}`);
    } else if (rel > RATE_TOLERANCE) {
      fail(`${name}: ${n} messages, want ${expected} (${want.rate_hz} Hz x ${expect.seconds} s) within 2 %`);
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
