// canopy-fw --mavlink driven by node-mavlink as the ground station, over UDP on loopback (no
// simulator: the firmware idles on its bus and still serves the link):
//   node sitl_params.js <canopy-fw>          (node-mavlink on NODE_PATH)
// HEARTBEAT (quadrotor, generic autopilot, disarmed); the full parameter list against the CLI's
// `get` (count, names, order, values); PARAM_SET accepted and seen by the CLI; refusals (out of
// range, unknown name) answered with the old value / a STATUSTEXT; garbage ignored.
'use strict';
const { spawn } = require('child_process');
const dgram = require('dgram');
const fs = require('fs');
const mav = require('node-mavlink');

const fw = process.argv[2];
const REGISTRY = { ...mav.minimal.REGISTRY, ...mav.common.REGISTRY };
const bus = `mavsitl-${process.pid}`;
let passed = 0;
let failed = 0;
function check(ok, what) {
  if (ok) passed++; else { failed++; console.error('FAIL: ' + what); }
}

function freePort() {
  return new Promise((resolve) => {
    const s = dgram.createSocket('udp4');
    s.bind(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}

(async () => {
  const gcs = dgram.createSocket('udp4');
  await new Promise((r) => gcs.bind(0, '127.0.0.1', r));
  const gcsPort = gcs.address().port;
  const vehPort = await freePort();

  // Every frame from the vehicle, decoded, in arrival order; waiters look from a cursor on.
  const got = [];
  let wake = () => {};
  const splitter = new mav.MavLinkPacketSplitter();
  const parser = splitter.pipe(new mav.MavLinkPacketParser());
  parser.on('data', (p) => {
    const clazz = REGISTRY[p.header.msgid];
    if (clazz) got.push({ name: clazz.MSG_NAME, sysid: p.header.sysid, compid: p.header.compid, data: p.protocol.data(p.payload, clazz) });
    wake();
  });
  gcs.on('message', (m) => splitter.write(m));
  let cursor = 0;
  function waitFor(pred, ms, what) {
    return new Promise((resolve, reject) => {
      const timer = setTimeout(() => { wake = () => {}; reject(new Error(`timed out after ${ms} ms waiting for ${what}`)); }, ms);
      const look = () => {
        for (; cursor < got.length; cursor++) {
          if (pred(got[cursor])) { clearTimeout(timer); wake = () => {}; resolve(got[cursor++]); return; }
        }
      };
      wake = look;
      look();
    });
  }
  const proto = new mav.MavLinkProtocolV2(255, 190);
  let seq = 0;
  const send = (msg) => gcs.send(proto.serialize(msg, seq++ & 255), vehPort, '127.0.0.1');

  const child = spawn(fw, ['--bus', `local:${bus}`, '--mavlink', `udp:${vehPort}:127.0.0.1:${gcsPort}`], { stdio: ['pipe', 'pipe', 'pipe'] });
  let out = '';
  let err = '';
  child.stdout.on('data', (d) => { out += d; });
  child.stderr.on('data', (d) => { err += d; });
  const cli = async (line, until) => {
    out = '';
    child.stdin.write(line + '\n');
    const t0 = Date.now();
    while (!until(out) && Date.now() - t0 < 5000) await new Promise((r) => setTimeout(r, 20));
    return out;
  };

  try {
    const hb = await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'HEARTBEAT');
    check(hb.sysid === 1 && hb.compid === 1, `heartbeat from ${hb.sysid}/${hb.compid}`);
    check(hb.data.type === 2 && hb.data.autopilot === 0, `heartbeat type ${hb.data.type} autopilot ${hb.data.autopilot}`);
    check((hb.data.baseMode & 128) === 0, 'heartbeat says armed');

    // The whole list, against the CLI.
    const list = new mav.common.ParamRequestList();
    list.targetSystem = 1;
    list.targetComponent = 1;
    send(list);
    const values = new Map();
    let count = -1;
    while (count < 0 || values.size < count) {
      const f = await waitFor((x) => x.name === 'PARAM_VALUE', 10000, `PARAM_VALUE ${values.size} of ${count}`);
      count = f.data.paramCount;
      values.set(f.data.paramIndex, f.data);
    }
    const dump = await cli('get', (o) => (o.match(/^(# )?[a-z0-9_]+ = /mg) || []).length >= count);
    const lines = [...dump.matchAll(/^(?:# )?([a-z0-9_]+) = (\S+)/mg)].map((m) => ({ name: m[1], value: m[2] }));
    check(lines.length === count, `CLI get lists ${lines.length} parameters, PARAM_VALUE count ${count}`);
    for (let i = 0; i < Math.min(lines.length, count); i++) {
      const p = values.get(i);
      const l = lines[i];
      check(p && p.paramId === l.name, `index ${i}: PARAM_VALUE ${p && p.paramId}, CLI ${l.name}`);
      if (!p) continue;
      let want = Number(l.value);
      if (l.value === 'ON' || l.value === 'OFF') want = l.value === 'ON' ? 1 : 0;
      if (Number.isNaN(want)) {   // an enum: its index among the names `get NAME` allows
        const detail = await cli(`get ${l.name}`, (o) => /allowed [^\n]*\n/.test(o));
        const allowed = (detail.match(/allowed ([^\r\n]*)/) || ['', ''])[1].split(',').map((s) => s.trim());
        want = allowed.indexOf(l.value);
      }
      check(Math.abs(p.paramValue - want) <= 1e-6 * Math.max(1, Math.abs(want)), `${l.name}: PARAM_VALUE ${p.paramValue}, CLI ${l.value}`);
    }

    // Set, read back, and the CLI sees it.
    const set = (name, value, type) => {
      const m = new mav.common.ParamSet();
      m.targetSystem = 1;
      m.targetComponent = 1;
      m.paramId = name;
      m.paramValue = value;
      m.paramType = type;
      send(m);
    };
    const REAL32 = 9;
    set('rate_expo', 0.35, REAL32);
    const echo = await waitFor((f) => f.name === 'PARAM_VALUE' && f.data.paramId === 'rate_expo', 5000, 'rate_expo echo');
    check(Math.abs(echo.data.paramValue - 0.35) < 1e-6, `rate_expo echoed ${echo.data.paramValue}`);
    const after = await cli('get rate_expo', (o) => /rate_expo = /.test(o));
    check(/rate_expo = 0\.35\b/.test(after), `CLI after PARAM_SET: ${after.split('\n')[0]}`);

    set('rate_expo', 99, REAL32);
    const kept = await waitFor((f) => f.name === 'PARAM_VALUE' && f.data.paramId === 'rate_expo', 5000, 'refused rate_expo');
    check(Math.abs(kept.data.paramValue - 0.35) < 1e-6, `refused set answered ${kept.data.paramValue}, not the old 0.35`);
    const why = await waitFor((f) => f.name === 'STATUSTEXT', 5000, 'STATUSTEXT for the refusal');
    check(why.data.text.includes('rate_expo'), `refusal STATUSTEXT: ${why.data.text}`);
    console.log(`refusal: ${why.data.text}`);

    set('no_such_param', 1, REAL32);
    const unknown = await waitFor((f) => f.name === 'STATUSTEXT', 5000, 'STATUSTEXT for an unknown name');
    check(unknown.data.text.includes('no_such_param'), `unknown-name STATUSTEXT: ${unknown.data.text}`);

    // 17 characters: the wire holds 16 (no NUL), so the vehicle sees the first 16, names no
    // parameter and says so with the name it got.
    set('abcdefghijklmnopq', 1, REAL32);
    const long = await waitFor((f) => f.name === 'STATUSTEXT', 5000, 'STATUSTEXT for a 17-character name');
    check(long.data.text.includes("'abcdefghijklmnop'"), `17-character name STATUSTEXT: ${long.data.text}`);

    gcs.send(Buffer.from('fd0500000001ff1300deadbeef', 'hex'), vehPort, '127.0.0.1');   // garbage datagram
    const read = new mav.common.ParamRequestRead();
    read.targetSystem = 1;
    read.targetComponent = 1;
    read.paramId = 'loop_rate';
    read.paramIndex = -1;
    send(read);
    const lr = await waitFor((f) => f.name === 'PARAM_VALUE' && f.data.paramId === 'loop_rate', 5000, 'loop_rate after garbage');
    check(lr.data.paramValue === 1000, `loop_rate read ${lr.data.paramValue}`);
  } catch (e) {
    check(false, e.message);
  }
  child.kill('SIGTERM');
  await new Promise((r) => child.on('exit', r));
  gcs.close();
  try { fs.unlinkSync(`/dev/shm/canopy-bus-${bus}`); } catch (e) { /* already gone */ }
  const summary = (err.match(/canopy-fw: mavlink frames_in=.*/) || [''])[0];
  check(/sets_accepted=1 /.test(summary) && /sets_refused=1 /.test(summary) && /unknown_params=2 /.test(summary),
    `firmware's counters: ${summary}`);
  if (failed > 0) console.error(err.split('\n').slice(-15).join('\n'));
  console.log(`${passed} passed, ${failed} failed`);
  process.exit(failed === 0 ? 0 : 1);
})();
