// node-mavlink talks to the MatekF405 image in QEMU (netduinoplus2) over its console USART,
// which QEMU serves on a loopback TCP socket; the CLI and MAVLink share that port:
//   node f405_qemu.js <qemu-system-arm> <canopy_matekf405.elf> [--icount]
// The CLI's `get` first (text); then a ground-station HEARTBEAT hands the port to MAVLink: the
// vehicle's HEARTBEAT and SYS_STATUS, the full parameter list checked against `get` (count,
// names, order, values), ARM refused (QEMU has no IMU) with COMMAND_ACK DENIED and the
// refusal's STATUSTEXT; 3 s of silence gives the port back to the CLI, which answers `get NAME`
// for the enums. Exit 0 pass, 1 fail, 77 skipped (the image or QEMU missing).
// --icount (a measurement, docs/mavlink.md): QEMU's instruction-counted clock (qemu_f405.py's
// ICOUNT), no CLI listing before the session (a listing is itself a ~1 ms CLI job), and the
// CLI's `tasks` table after the hand-back: the rate loop's late starts across the session.
'use strict';
const { spawn } = require('child_process');
const fs = require('fs');
const net = require('net');
const { mav, VEHICLE, check, finish, failures, sleep, frames } = require('./gcs_link');

const [qemu, elf, flag] = process.argv.slice(2);
const icount = flag === '--icount';
const ICOUNT = 'shift=3,sleep=off';   // tests/board/qemu_f405.py
const BOOT_MS = 30000;
const BYTE_GAP_MS = 1;          // the USART model holds one received byte at a time
const STREAM_GAP_MS = 1500;     // no frame this long: the streams (1 Hz and faster) have stopped
const HANDBACK_MAX_MS = 20000;  // serial_mux::kIdleToCliUs (3 s of board time) and QEMU's lag
const MAV_RESULT_ACCEPTED = 0;
const MAV_PARAM_TYPE_UINT8 = 1;
const CMD_ARM_DISARM = 400;
if (!fs.existsSync(elf)) { console.log(`skipped: no MatekF405 image at ${elf} (build the matekf405 preset)`); process.exit(77); }
const which = require('child_process').spawnSync('sh', ['-c', `command -v ${qemu}`]);
if (which.status !== 0) { console.log(`skipped: ${qemu} is missing (Debian package qemu-system-arm)`); process.exit(77); }

const freePort = () => new Promise((resolve) => {
  const s = net.createServer();
  s.listen(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => resolve(p)); });
});

(async () => {
  const port = await freePort();
  const vm = spawn(qemu, ['-M', 'netduinoplus2', '-nographic', '-monitor', 'none', '-kernel', elf,
    ...(icount ? ['-icount', ICOUNT] : []), '-serial', `tcp:127.0.0.1:${port},server=on,wait=on`, '-serial', 'null', '-serial', 'null'], { stdio: ['ignore', 'pipe', 'pipe'] });
  let sock = null;
  for (let i = 0; i < 200 && !sock; i++) {
    sock = await new Promise((resolve) => {
      const s = net.connect(port, '127.0.0.1', () => resolve(s));
      s.on('error', () => resolve(null));
    });
    if (!sock) await sleep(50);
  }
  if (!sock) { console.error('FAIL: QEMU never opened its serial socket'); vm.kill(); process.exit(1); }

  // Every byte goes to the text log and to the MAVLink splitter (which skips text).
  const writeSlow = async (buf) => { for (const b of buf) { sock.write(Buffer.from([b])); await sleep(BYTE_GAP_MS); } };
  let text = '';
  const link = frames(writeSlow);
  const { got, waitFor, send } = link;
  sock.on('data', (d) => { text += d.toString('latin1'); link.feed(d); });
  const waitText = async (re, ms, what) => {
    const t0 = Date.now();
    while (!re.test(text)) {
      if (Date.now() - t0 > ms) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
      await sleep(20);
    }
    return text.match(re);
  };
  const cli = async (line, until, what) => {
    text = '';
    await writeSlow(Buffer.from(line + '\r'));
    await waitText(until, 10000, what);
    const quiet = async () => { let n = -1; while (n !== text.length) { n = text.length; await sleep(300); } };
    await quiet();
    return text;
  };
  const gcsHeartbeat = () => {
    const hb = new mav.minimal.Heartbeat();
    hb.type = 6;           // MAV_TYPE_GCS
    hb.autopilot = 8;      // MAV_AUTOPILOT_INVALID
    hb.mavlinkVersion = 3;
    return send(hb);
  };

  try {
    await waitText(/Canopy CLI .*type 'help'/, BOOT_MS, 'the boot prompt');
    await waitText(/mavlink: on USART1 with the CLI at 115200 baud/, 5000, 'the "mavlink: on USART1" boot line');
    check(got.length === 0, `${got.length} MAVLink frames before any ground station spoke`);

    // The CLI's listing (text), before MAVLink takes the port.
    const listing = icount ? '' : await cli('get', /ser_baud = \S+\r\n/, 'the CLI get listing');
    const lines = [...listing.matchAll(/^(?:# )?([a-z0-9_]+) = (\S+)\r$/mg)].map((m) => ({ name: m[1], value: m[2] }));
    check(icount || lines.length > 50, `CLI get listed ${lines.length} parameters`);

    // A ground station's heartbeat: the port is MAVLink's.
    await gcsHeartbeat();
    const hb = await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'the vehicle HEARTBEAT');
    check(hb.sysid === 1 && hb.data.type === 2 && hb.data.autopilot === 0, `HEARTBEAT from ${hb.sysid}: type ${hb.data.type} autopilot ${hb.data.autopilot}`);
    check((hb.data.baseMode & 128) === 0, 'HEARTBEAT says armed');
    const ss = await waitFor((f) => f.name === 'SYS_STATUS', 5000, 'SYS_STATUS');
    check((ss.data.onboardControlSensorsHealth & 3) !== 3, `SYS_STATUS says gyro and accel healthy in QEMU: ${ss.data.onboardControlSensorsHealth}`);

    await send(mav.common.ParamRequestList, VEHICLE);
    const values = new Map();
    let count = -1;
    let keepAlive = Date.now();
    while (count < 0 || values.size < count) {
      if (Date.now() - keepAlive > 1000) { await gcsHeartbeat(); keepAlive = Date.now(); }
      const f = await waitFor((x) => x.name === 'PARAM_VALUE', 10000, `PARAM_VALUE ${values.size} of ${count}`);
      count = f.data.paramCount;
      values.set(f.data.paramIndex, f.data);
    }
    check(icount || count === lines.length, `PARAM_VALUE count ${count}, CLI get ${lines.length}`);
    const enums = [];
    for (let i = 0; i < (icount ? 0 : Math.min(count, lines.length)); i++) {
      const p = values.get(i);
      const l = lines[i];
      check(p && p.paramId === l.name, `index ${i}: PARAM_VALUE ${p && p.paramId}, CLI ${l.name}`);
      if (!p) continue;
      if (p.paramType === MAV_PARAM_TYPE_UINT8 && l.value !== 'ON' && l.value !== 'OFF') { enums.push({ p, l }); continue; }
      const want = l.value === 'ON' ? 1 : l.value === 'OFF' ? 0 : Number(l.value);
      check(Math.abs(p.paramValue - want) <= 1e-6 * Math.max(1, Math.abs(want)), `${l.name}: PARAM_VALUE ${p.paramValue}, CLI ${l.value}`);
    }

    // ARM: refused (no IMU in QEMU), with the reason.
    const from = link.cursor;
    await send(mav.common.CommandLong, { ...VEHICLE, command: CMD_ARM_DISARM, _param1: 1 });
    const ack = await link.ackOf(CMD_ARM_DISARM);
    check(ack.data.result !== MAV_RESULT_ACCEPTED, `ARM accepted in QEMU (result ${ack.data.result})`);
    link.cursor = from;
    const why = await waitFor((f) => f.name === 'STATUSTEXT' && /arm refused/.test(f.data.text), 5000, 'the refusal STATUSTEXT');
    check(/sensors_unhealthy/.test(why.data.text), `refusal names no sensor: ${why.data.text}`);
    console.log(`ARM: COMMAND_ACK result ${ack.data.result}, STATUSTEXT "${why.data.text}"`);
    const after = await waitFor((f) => f.name === 'HEARTBEAT', 3000, 'a HEARTBEAT after the refusal');
    check((after.data.baseMode & 128) === 0, 'armed after a refused ARM');

    // Silence: the port is the CLI's again (its streams stop: board time, which under a loaded
    // QEMU runs behind the wall clock, decides when); the enums' allowed names give their indices.
    const quietSince = Date.now();
    for (let n = -1; n !== got.length;) {
      if (Date.now() - quietSince > HANDBACK_MAX_MS) throw new Error(`MAVLink still streaming ${HANDBACK_MAX_MS} ms after the ground station fell silent`);
      n = got.length;
      await sleep(STREAM_GAP_MS);
    }
    console.log(`the streams stopped ${Date.now() - quietSince} ms after the last ground-station frame`);
    if (icount) {
      const t = await cli('tasks', /total[^\r\n]*\r?\n/i, 'the tasks table');
      console.log(`-icount ${ICOUNT}: tasks after the session (${count} PARAM_VALUEs, streams, a refused ARM):`);
      console.log(t.split('\n').filter((l) => /^id |^0[01] |total/i.test(l)).join('\n'));
    }
    for (const { p, l } of enums) {
      const detail = await cli(`get ${l.name}`, new RegExp(`allowed [^\\r\\n]*\\r\\n`), `get ${l.name}`);
      const allowed = (detail.match(/allowed ([^\r\n]*)/) || ['', ''])[1].split(/[,|\s]+/).filter((s) => s);
      check(p.paramValue === allowed.indexOf(l.value), `${l.name}: PARAM_VALUE ${p.paramValue}, CLI ${l.value} of ${allowed}`);
    }
    check(icount || enums.some(({ l }) => l.name === 'ser_baud'), 'ser_baud is not among the enum parameters');
    if (!icount) console.log(`${count} parameters match the CLI (${enums.length} enums by name); the CLI answered again after the hand-back`);
  } catch (x) {
    check(false, x.message);
  }
  sock.destroy();
  vm.kill('SIGKILL');
  if (failures() > 0) console.error('---- serial text (tail) ----\n' + text.slice(-1500));
  finish();
})();
