// Offboard and a mission against `canopy sitl`, node-mavlink the only ground station and pilot:
//   node sitl_mission.js <canopy> <docs/mavlink.md> <work dir>          (node-mavlink on NODE_PATH)
// 1. docs/mavlink.md's square.js, run as the newcomer runs it (extracted from the doc, so the doc
//    cannot rot): arm, NAV_TAKEOFF to 3 m, a 4 m square on SET_POSITION_TARGET_LOCAL_NED in
//    offboard mode (each corner reached in LOCAL_POSITION_NED), NAV_LAND, disarm; exit 0.
// 2. Then here: a NaN and a body-frame setpoint refused (STATUSTEXT), a global-frame mission item
//    refused (MAV_MISSION_UNSUPPORTED_FRAME); upload a mission (takeoff, three waypoints, land) with MISSION_COUNT /
//    MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK, read it back (MISSION_REQUEST_LIST),
//    fly it in mission mode: MISSION_ITEM_REACHED for every item in order, each waypoint reached
//    in LOCAL_POSITION_NED, MISSION_CURRENT streamed, then landed (EXTENDED_SYS_STATE on ground)
//    and disarmed (HEARTBEAT); canopy-fw's counters at exit agree.
'use strict';
const { spawn } = require('child_process');
const fs = require('fs');
const path = require('path');
const { mav, VEHICLE, check, finish, failures, sleep, freePort, udp } = require('./gcs_link');

const [canopy, doc, work] = process.argv.slice(2);
const ACCEPTED = 0, MISSION = 6, ON_GROUND = 1, LOCAL_NED = 1;
const WAYPOINT = 16, LAND = 21, TAKEOFF = 22;
const WAYPOINTS = [[4, 0, -3], [4, 4, -3], [0, 4, -3]];
function extractSquare() {   // the ```js block after the square.js marker
  const text = fs.readFileSync(doc, 'utf8');
  const at = text.indexOf('<!-- square.js');
  if (at < 0) throw new Error(`${doc} has no "<!-- square.js" marker`);
  const m = /```js\n([\s\S]*?)```/.exec(text.slice(at));
  if (!m) throw new Error(`${doc}: no js block after the square.js marker`);
  const file = path.join(work, 'square.js');
  fs.writeFileSync(file, m[1]);
  return file;
}

(async () => {
  fs.mkdirSync(work, { recursive: true });
  const vehPort = await freePort();
  const gcsPort = await freePort();
  const sitl = spawn(canopy, ['sitl', '--mavlink', `udp:${vehPort}:127.0.0.1:${gcsPort}`],
                     { env: { ...process.env, TMPDIR: work }, stdio: ['ignore', 'pipe', 'pipe'] });
  let sitlOut = '';
  sitl.stdout.on('data', (d) => { sitlOut += d; });
  sitl.stderr.on('data', (d) => { sitlOut += d; });
  let sitlExit = null;
  sitl.on('exit', (code) => { sitlExit = code; });
  const stop = () => { if (sitlExit === null) sitl.kill('SIGTERM'); };
  let link = null;   // the mission part's ground station
  process.on('exit', stop);
  try {
    // ---- 1. the doc's script --------------------------------------------------------------
    const square = extractSquare();
    const t0 = Date.now();
    const child = spawn(process.execPath, [square],
                        { env: { ...process.env, VEHICLE_PORT: String(vehPort), GCS_PORT: String(gcsPort) } });
    let out = '';
    child.stdout.on('data', (d) => { out += d; });
    child.stderr.on('data', (d) => { out += d; });
    const code = await new Promise((r) => {
      const t = setTimeout(() => child.kill('SIGKILL'), 60000);
      child.on('exit', (c) => { clearTimeout(t); r(c); });
    });
    process.stdout.write(out.split('\n').map((l) => `  square.js: ${l}`).join('\n') + '\n');
    check(code === 0, `docs/mavlink.md's square.js exited ${code}`);
    for (let i = 0; i < 4; i++) check(out.includes(`corner ${i}:`), `square.js reached corner ${i}`);
    check(out.includes('landed and disarmed'), 'square.js: landed and disarmed');
    console.log(`square: ${((Date.now() - t0) / 1000).toFixed(1)} s`);

    // ---- 2. a mission ---------------------------------------------------------------------
    link = await udp(vehPort, gcsPort);
    const { got, waitFor, latest, send, command, ackOf } = link;
    link.onFrame = (f) => { if (f.name === 'STATUSTEXT') console.log(`  vehicle: ${f.data.text}`); };
    const target = VEHICLE;
    const sticks = setInterval(() => send(mav.common.ManualControl, { target: 1, x: 0, y: 0, z: 0, r: 0 }), 50);
    const t1 = Date.now();

    // Bad offboard setpoints: refused and said (once per run), the vehicle untouched.
    const bad = { ...target, coordinateFrame: LOCAL_NED, typeMask: 0xDF8, x: NaN, y: 0, z: -3 };
    send(mav.common.SetPositionTargetLocalNed, bad);
    send(mav.common.SetPositionTargetLocalNed, { ...bad, x: 0, coordinateFrame: 8 });   // BODY_NED
    await waitFor((x) => x.name === 'STATUSTEXT' && x.data.text.startsWith('offboard: x nan refused'), 5000,
                  'the NaN setpoint refusal');
    // A mission item in a global frame: MAV_MISSION_UNSUPPORTED_FRAME, nothing stored.
    send(mav.common.MissionCount, { ...target, count: 1, missionType: 0 });
    await waitFor((x) => x.name === 'MISSION_REQUEST_INT' && x.data.seq === 0, 5000, 'MISSION_REQUEST_INT 0');
    send(mav.common.MissionItemInt, { ...target, seq: 0, frame: 0, command: WAYPOINT, current: 0, autocontinue: 1,
                                      param1: 0, param2: 0, param3: 0, param4: 0, x: 0, y: 0, z: 3, missionType: 0 });
    const refused = await waitFor((x) => x.name === 'MISSION_ACK', 5000, 'the refusal MISSION_ACK');
    check(refused.data.type === 2, `global-frame item: MISSION_ACK ${refused.data.type}, wanted UNSUPPORTED_FRAME (2)`);

    const items = [[TAKEOFF, 0, 0, -3], ...WAYPOINTS.map((w) => [WAYPOINT, ...w]), [LAND, 0, 0, 0]];
    send(mav.common.MissionCount, { ...target, count: items.length, missionType: 0 });
    for (;;) {
      const f = await waitFor((x) => x.name === 'MISSION_REQUEST_INT' || x.name === 'MISSION_ACK', 5000, 'the upload');
      if (f.name === 'MISSION_ACK') {
        check(f.data.type === ACCEPTED, `MISSION_ACK ${f.data.type}, wanted MAV_MISSION_ACCEPTED`);
        break;
      }
      const [cmd, x, y, z] = items[f.data.seq];
      send(mav.common.MissionItemInt, { ...target, seq: f.data.seq, frame: LOCAL_NED, command: cmd, current: 0,
                                        autocontinue: 1, param1: 0, param2: 0, param3: 0, param4: NaN,
                                        x: Math.round(x * 1e4), y: Math.round(y * 1e4), z, missionType: 0 });
    }
    send(mav.common.MissionRequestList, { ...target, missionType: 0 });
    const count = await waitFor((x) => x.name === 'MISSION_COUNT', 5000, 'MISSION_COUNT');
    check(count.data.count === items.length, `downloaded count ${count.data.count}`);
    send(mav.common.MissionRequestInt, { ...target, seq: 2, missionType: 0 });
    const back = await waitFor((x) => x.name === 'MISSION_ITEM_INT', 5000, 'MISSION_ITEM_INT');
    check(back.data.x === 40000 && back.data.y === 40000 && back.data.z === -3 && back.data.command === WAYPOINT,
          `item 2 read back: ${JSON.stringify(back.data)}`);
    send(mav.common.MissionAck, { ...target, type: ACCEPTED, missionType: 0 });

    command(176, [1, MISSION]);   // mission mode, then arm: the mission starts
    const modeAck = await ackOf(176);
    check(modeAck.data.result === ACCEPTED, `DO_SET_MODE mission: result ${modeAck.data.result}`);
    for (let tries = 0; ; tries++) {   // arm (the pilot link needs a moment to be fresh)
      command(400, [1]);
      const ack = await ackOf(400);
      if (ack.data.result === ACCEPTED) break;
      if (tries > 10) throw new Error('arming refused 10 times');
      await sleep(1000);
    }
    for (let i = 0; i < items.length; i++) {
      const r = await waitFor((x) => x.name === 'MISSION_ITEM_REACHED', 25000, `MISSION_ITEM_REACHED ${i}`);
      check(r.data.seq === i, `MISSION_ITEM_REACHED ${r.data.seq}, wanted ${i}`);
      const p = latest('LOCAL_POSITION_NED');
      console.log(`item ${r.data.seq} reached: x ${p.x.toFixed(2)} y ${p.y.toFixed(2)} z ${p.z.toFixed(2)}`);
      const [cmd, x, y, z] = items[i];
      if (cmd === WAYPOINT) check(Math.hypot(p.x - x, p.y - y, p.z - z) < 1.0, `waypoint ${i} position`);
      if (cmd === TAKEOFF) check(Math.abs(p.z - z) < 1.0, `takeoff height ${p.z}`);
    }
    const cur = got.filter((x) => x.name === 'MISSION_CURRENT');
    check(cur.length > 0 && cur.some((c) => c.data.total === items.length), 'MISSION_CURRENT streamed with the total');
    await waitFor((x) => x.name === 'EXTENDED_SYS_STATE' && x.data.landedState === ON_GROUND, 5000, 'on ground');
    await waitFor((x) => x.name === 'HEARTBEAT' && (x.data.baseMode & 128) === 0, 5000, 'disarmed');
    check(true, 'landed and disarmed');
    console.log(`mission: ${((Date.now() - t1) / 1000).toFixed(1)} s`);
    clearInterval(sticks);
    link.close();
  } catch (e) {
    check(false, e.message);
    for (const n of ['HEARTBEAT', 'LOCAL_POSITION_NED', 'EXTENDED_SYS_STATE', 'MISSION_CURRENT']) {
      const last = link && link.latest(n);
      if (last) console.error(`  last ${n}: ${JSON.stringify(last)}`);
    }
  }
  stop();
  await new Promise((r) => (sitlExit !== null ? r() : sitl.on('exit', r)));
  if (failures() > 0) console.error(sitlOut.split('\n').slice(-20).join('\n'));
  check(sitlExit === 0, `canopy sitl exited ${sitlExit} on SIGTERM`);
  const fwLog = (sitlOut.match(/logs in (\S+)\)/) || [])[1];
  const summary = fwLog && fs.existsSync(`${fwLog}/canopy-fw.log`)
    ? (fs.readFileSync(`${fwLog}/canopy-fw.log`, 'utf8').match(/canopy-fw: mavlink offboard_accepted=.*/) || [''])[0] : '';
  check(/offboard_refused=2\b/.test(summary) && /mission_items_reached=5\b/.test(summary) && /mission_refused=1\b/.test(summary),
        `firmware's offboard / mission counters: ${summary || '(no canopy-fw.log)'}`);
  finish();
})();
