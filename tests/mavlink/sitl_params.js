// canopy-fw --mavlink driven by node-mavlink as the ground station, over UDP on loopback (no
// simulator: the firmware idles on its bus and still serves the link):
//   node sitl_params.js <canopy-fw>          (node-mavlink on NODE_PATH)
// HEARTBEAT (quadrotor, generic autopilot, disarmed); the full parameter list against the CLI's
// `get` (count, names, order, values); PARAM_SET accepted and seen by the CLI; refusals (out of
// range, unknown name) answered with the old value / a STATUSTEXT; garbage ignored.
'use strict';
const { mav, VEHICLE, check, finish, failures, sleep, freePort, udp, fw } = require('./gcs_link');

(async () => {
  const link = await udp(await freePort());
  const { waitFor, send } = link;
  const child = fw(process.argv[2], link, [], ['pipe', 'pipe', 'pipe']);
  let out = '';
  child.stdout.on('data', (d) => { out += d; });
  const cli = async (line, until) => {
    out = '';
    child.stdin.write(line + '\n');
    const t0 = Date.now();
    while (!until(out) && Date.now() - t0 < 5000) await sleep(20);
    return out;
  };

  try {
    const hb = await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'HEARTBEAT');
    check(hb.sysid === 1 && hb.compid === 1, `heartbeat from ${hb.sysid}/${hb.compid}`);
    check(hb.data.type === 2 && hb.data.autopilot === 0, `heartbeat type ${hb.data.type} autopilot ${hb.data.autopilot}`);
    check((hb.data.baseMode & 128) === 0, 'heartbeat says armed');

    // The whole list, against the CLI.
    send(mav.common.ParamRequestList, VEHICLE);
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
    const set = (name, value, type) =>
      send(mav.common.ParamSet, { ...VEHICLE, paramId: name, paramValue: value, paramType: type });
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

    link.raw(Buffer.from('fd0500000001ff1300deadbeef', 'hex'));   // garbage datagram
    send(mav.common.ParamRequestRead, { ...VEHICLE, paramId: 'loop_rate', paramIndex: -1 });
    const lr = await waitFor((f) => f.name === 'PARAM_VALUE' && f.data.paramId === 'loop_rate', 5000, 'loop_rate after garbage');
    check(lr.data.paramValue === 1000, `loop_rate read ${lr.data.paramValue}`);
  } catch (e) {
    check(false, e.message);
  }
  await child.stop();
  link.close();
  const summary = child.summary();
  check(/sets_accepted=1 /.test(summary) && /sets_refused=1 /.test(summary) && /unknown_params=2 /.test(summary),
    `firmware's counters: ${summary}`);
  if (failures() > 0) console.error(child.err.split('\n').slice(-15).join('\n'));
  finish();
})();
