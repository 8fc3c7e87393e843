// canopy-fw --mavlink: telemetry streams and commands, driven by node-mavlink as the ground station
// over UDP on loopback (no simulator: the firmware idles on its bus, no IMU sample ever comes, so
// arming must be refused with the vehicle's reasons):
//   node sitl_commands.js <canopy-fw>          (node-mavlink on NODE_PATH)
// Streams (SYS_STATUS, ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU, RC_CHANNELS,
// SERVO_OUTPUT_RAW, EXTENDED_SYS_STATE) arrive; SET_MESSAGE_INTERVAL changes a rate and
// MESSAGE_INTERVAL reads it back; a refused arm (COMMAND_ACK DENIED + STATUSTEXT naming the
// failing checks); DO_SET_MODE to a Canopy mode (seen in HEARTBEAT.custom_mode) and to one that
// does not exist (DENIED); AUTOPILOT_VERSION carries the build's version; reboot and an
// unknown command UNSUPPORTED, takeoff disarmed DENIED, offboard with no setpoint TEMPORARILY_REJECTED; NaN parameters DENIED; garbage, a bad CRC and an unknown id counted
// by the firmware; a 10x flood of commands each answered.
'use strict';
const { spawn } = require('child_process');
const { mav, VEHICLE, check, finish, failures, sleep, freePort, udp, fw } = require('./gcs_link');

const ACCEPTED = 0, TEMP_REJECTED = 1, DENIED = 2, UNSUPPORTED = 3;

(async () => {
  const link = await udp(await freePort());
  const { got, waitFor, send, command, ackOf } = link;
  const child = fw(process.argv[2], link);

  try {
    await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'HEARTBEAT');
    // One second of streams (ATTITUDE_QUATERNION is off by default: ask for it at 5 Hz).
    command(511, [31, 200000]);
    check((await ackOf(511)).data.result === ACCEPTED, 'SET_MESSAGE_INTERVAL ATTITUDE_QUATERNION accepted');
    const t0 = Date.now();
    await sleep(1100);
    const seen = (name) => got.filter((f) => f.name === name && f.t >= t0).length;
    for (const name of ['SYS_STATUS', 'EXTENDED_SYS_STATE', 'ATTITUDE', 'ATTITUDE_QUATERNION', 'LOCAL_POSITION_NED',
      'HIGHRES_IMU', 'RC_CHANNELS', 'SERVO_OUTPUT_RAW']) {
      check(seen(name) >= 1, `${name}: ${seen(name)} in 1.1 s`);
    }
    check(seen('ATTITUDE') >= 13 && seen('ATTITUDE') <= 19, `ATTITUDE at 15 Hz: ${seen('ATTITUDE')} in 1.1 s`);
    const ss = got.filter((f) => f.name === 'SYS_STATUS').pop();
    check(ss && (ss.data.onboardControlSensorsPresent & 1) && !(ss.data.onboardControlSensorsHealth & 1),
      'SYS_STATUS: gyro present, not healthy (no IMU sample)');
    check(ss && ss.data.voltageBattery === 65535 && ss.data.batteryRemaining === -1, 'SYS_STATUS: no battery');
    const ext = got.filter((f) => f.name === 'EXTENDED_SYS_STATE').pop();
    check(ext && ext.data.landedState === 1, `EXTENDED_SYS_STATE landed_state ${ext && ext.data.landedState}`);

    // Rates: set, read back, observe.
    command(511, [30, 50000]);
    check((await ackOf(511)).data.result === ACCEPTED, 'SET_MESSAGE_INTERVAL ATTITUDE 50 ms accepted');
    command(510, [30]);
    const mi = await waitFor((f) => f.name === 'MESSAGE_INTERVAL', 5000, 'MESSAGE_INTERVAL');
    check(mi.data.messageId === 30 && mi.data.intervalUs === 50000, `MESSAGE_INTERVAL ${mi.data.messageId} ${mi.data.intervalUs}`);
    const t1 = Date.now();
    await sleep(1000);
    const fast = got.filter((f) => f.name === 'ATTITUDE' && f.t >= t1).length;
    check(fast >= 16 && fast <= 24, `ATTITUDE at 20 Hz: ${fast} in 1 s`);
    command(511, [31337, 50000]);
    check((await ackOf(511)).data.result === DENIED, 'SET_MESSAGE_INTERVAL of no stream denied');

    // Arming refused with the vehicle's reasons (chunks of one STATUSTEXT id joined).
    const mark = got.length;
    command(400, [1]);
    const arm = await ackOf(400);
    check(arm.data.result === DENIED, `arm ack ${arm.data.result}`);
    link.cursor = mark;   // the STATUSTEXT goes out just before its COMMAND_ACK
    const first = await waitFor((f) => f.name === 'STATUSTEXT' && f.data.text.startsWith('arm refused'), 5000, 'arm STATUSTEXT');
    let why = first.data.text;
    if (first.data.id !== 0) {
      for (const f of got.filter((g) => g.name === 'STATUSTEXT' && g.data.id === first.data.id && g.data.chunkSeq > 0)) why += f.data.text;
    }
    check(/sensors_unhealthy/.test(why) && /not_calibrated/.test(why), `arm refusal: ${why}`);
    console.log(`arm refusal: ${why}`);

    // Modes.
    command(176, [1, 0]);   // rate
    check((await ackOf(176)).data.result === ACCEPTED, 'DO_SET_MODE rate accepted');
    const hb = await waitFor((f) => f.name === 'HEARTBEAT' && f.data.customMode === 0, 3000, 'HEARTBEAT in rate mode');
    check((hb.data.baseMode & 1) === 1 && (hb.data.baseMode & 128) === 0, `heartbeat base_mode ${hb.data.baseMode}`);
    command(176, [1, 9]);
    check((await ackOf(176)).data.result === DENIED, 'DO_SET_MODE 9 denied');
    // The same through COMMAND_INT: angle needs an attitude estimate this idle vehicle lacks.
    const ci = new mav.common.CommandInt();
    Object.assign(ci, { ...VEHICLE, command: 176, _param1: 1, _param2: 1 });
    const ciMark = got.length;
    send(ci);
    const ciAck = await ackOf(176);
    check(ciAck.data.result === TEMP_REJECTED, `COMMAND_INT DO_SET_MODE angle: result ${ciAck.data.result}`);
    link.cursor = ciMark;
    const ciWhy = await waitFor((f) => f.name === 'STATUSTEXT' && /mode angle refused/.test(f.data.text), 3000, 'angle refusal');
    check(/no_attitude_estimate/.test(ciWhy.data.text), `angle refusal: ${ciWhy.data.text}`);
    await ackOf(176);   // past it again
    command(176, [1, 3]);   // poshold: no position estimate here
    check((await ackOf(176)).data.result === TEMP_REJECTED, 'DO_SET_MODE poshold temporarily rejected');

    // Requests and what is not offered.
    command(512, [148]);
    const av = await waitFor((f) => f.name === 'AUTOPILOT_VERSION', 5000, 'AUTOPILOT_VERSION');
    const version = (await new Promise((r) => { const v = spawn(process.argv[2], ['--version']); let o = ''; v.stdout.on('data', (d) => { o += d; }); v.on('exit', () => r(o)); })).match(/(\d+)\.(\d+)\.(\d+)/);
    const want = ((+version[1]) << 24 | (+version[2]) << 16 | (+version[3]) << 8 | 255) >>> 0;
    check(av.data.flightSwVersion === want, `AUTOPILOT_VERSION ${av.data.flightSwVersion.toString(16)}, --version ${version[0]}`);
    command(246, [1]);
    check((await ackOf(246)).data.result === UNSUPPORTED, 'reboot unsupported in SITL');
    command(22, [0, 0, 0, 0, 0, 0, 3]);
    check((await ackOf(22)).data.result === DENIED, 'takeoff denied while disarmed');
    command(176, [1, 5]);
    check((await ackOf(176)).data.result === TEMP_REJECTED, 'offboard mode rejected without a setpoint');
    command(31000, []);
    check((await ackOf(31000)).data.result === UNSUPPORTED, 'unknown command unsupported');
    command(400, [NaN]);
    check((await ackOf(400)).data.result === DENIED, 'NaN arm parameter denied');

    // Bad bytes: garbage, a bad CRC, an unknown message id.
    link.raw(Buffer.from('00ff13deadbeef42', 'hex'));
    const good = Buffer.from(link.proto.serialize(Object.assign(new mav.common.CommandLong(), { ...VEHICLE, command: 520 }), 7));
    const bad = Buffer.from(good);
    bad[bad.length - 1] ^= 0xFF;
    link.raw(bad);
    const unknown = Buffer.from(good);
    unknown[7] = 0x34; unknown[8] = 0x12; unknown[9] = 0x00;   // msgid 0x1234: no such message
    link.raw(unknown);

    // A 10x flood: 100 commands in one burst (ground stations send ~10/s), each answered.
    const before = got.filter((f) => f.name === 'COMMAND_ACK' && f.data.command === 510).length;
    for (let i = 0; i < 100; i++) command(510, [30]);
    await sleep(1500);
    const answered = got.filter((f) => f.name === 'COMMAND_ACK' && f.data.command === 510).length - before;
    check(answered >= 100, `flood: ${answered} of 100 commands answered`);
  } catch (e) {
    check(false, e.message);
  }
  await child.stop();
  link.close();
  const summary = child.summary();
  check(/bad_crc=1\b/.test(summary) && /unknown_id=1\b/.test(summary) && !/garbage_bytes=0\b/.test(summary),
    `firmware's drop counters: ${summary}`);
  check(/commands_unsupported=2\b/.test(summary) && /queue_full=0\b/.test(summary), `firmware's command counters: ${summary}`);
  if (failures() > 0) console.error(child.err.split('\n').slice(-15).join('\n'));
  finish();
})();
