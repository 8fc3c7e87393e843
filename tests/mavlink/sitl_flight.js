// A flight flown from node-mavlink alone: canopy-sim (no mission, no pilot) and canopy-fw
// --mavlink in lockstep, the ground station's MANUAL_CONTROL as the only sticks:
//   node sitl_flight.js <canopy-sim> <canopy-fw>          (node-mavlink on NODE_PATH)
// Arming refused with the throttle up (COMMAND_ACK DENIED + STATUSTEXT throttle_not_low), then
// armed by command; DO_SET_MODE althold; climb past 3 m (LOCAL_POSITION_NED, EXTENDED_SYS_STATE
// in air) and hold; a 10x flood of requests during the hover, each answered, while the rate loop
// keeps its deadlines (canopy-fw's deadline line); NAV_LAND: the vehicle descends, lands and
// disarms with no failsafe said (EXTENDED_SYS_STATE on ground, HEARTBEAT); armed again and
// climbing, MANUAL_CONTROL stops: the RC-loss failsafe is announced, the vehicle lands and
// disarms.
'use strict';
const { spawn } = require('child_process');
const { mav, check, finish, failures, sleep, freePort, udp, fw } = require('./gcs_link');

const [sim, fwPath] = process.argv.slice(2);
const SPEED = '1';                    // simulated seconds per wall second (real time: the sticks' 500 ms RC-loss timeout is then 500 ms of wall time for node's event loop)
const ACCEPTED = 0, DENIED = 2, ALTHOLD = 2, ON_GROUND = 1, IN_AIR = 2;

(async () => {
  const link = await udp(await freePort());
  const { got, waitFor, latest, send, command, ackOf } = link;

  // The sticks, sent at 20 Hz of wall time while `sticksOn`.
  let throttle = 0;
  let sticksOn = true;
  const stickTimer = setInterval(() => {
    if (!sticksOn) return;
    const m = new mav.common.ManualControl();
    m.target = 1; m.x = 0; m.y = 0; m.r = 0; m.z = Math.round(throttle * 1000);
    send(m);
  }, 50);

  const fwChild = fw(fwPath, link, ['--console', 'none']);
  const simChild = spawn(sim, ['--bus', `local:${fwChild.bus}`, '--speed', SPEED, '--duration', '120', '--quiet']);
  let simErr = '';
  simChild.stderr.on('data', (d) => { simErr += d; });

  try {
    await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'HEARTBEAT');
    // Calibrated and estimating: arming can only fail for the throttle now.
    const t0 = Date.now();
    while (Date.now() - t0 < 20000) {
      const ss = latest('SYS_STATUS');
      if (ss && (ss.onboardControlSensorsHealth & 0x200003) === 0x200003) break;   // gyro, accel, AHRS
      await sleep(100);
    }
    throttle = 0.8;
    await sleep(300);
    let mark = got.length;
    command(400, [1]);
    check((await ackOf(400)).data.result === DENIED, 'arm with throttle up refused');
    link.cursor = mark;
    const why = await waitFor((f) => f.name === 'STATUSTEXT' && f.data.text.startsWith('arm refused'), 3000, 'arm refusal text');
    check(/throttle_not_low/.test(why.data.text), `refusal: ${why.data.text}`);
    throttle = 0;
    command(176, [1, ALTHOLD]);
    check((await ackOf(176)).data.result === ACCEPTED, 'DO_SET_MODE althold accepted');
    await sleep(300);
    let armed = false;
    for (let i = 0; i < 20 && !armed; i++) {   // the vehicle may still be settling
      command(400, [1]);
      armed = (await ackOf(400)).data.result === ACCEPTED;
      if (!armed) await sleep(250);
    }
    check(armed, 'arm accepted');
    await waitFor((f) => f.name === 'HEARTBEAT' && (f.data.baseMode & 128) && f.data.customMode === ALTHOLD, 3000, 'armed althold HEARTBEAT');

    throttle = 0.85;   // climb
    const up = await waitFor((f) => f.name === 'LOCAL_POSITION_NED' && f.data.z < -3.0, 45000, 'climb past 3 m');   // wall ms: the sim may run below SPEED on a loaded machine
    throttle = 0.5;    // hold
    console.log(`climbed: z ${up.data.z.toFixed(2)} m`);
    await waitFor((f) => f.name === 'EXTENDED_SYS_STATE' && f.data.landedState === IN_AIR, 5000, 'EXTENDED_SYS_STATE in air');

    // A 10x flood while hovering: 200 requests in one second (ground stations send ~20).
    const before = got.filter((f) => f.name === 'COMMAND_ACK' && f.data.command === 510).length;
    for (let i = 0; i < 200; i++) { command(510, [30]); if (i % 20 === 19) await sleep(100); }
    await sleep(1000);
    const answered = got.filter((f) => f.name === 'COMMAND_ACK' && f.data.command === 510).length - before;
    check(answered === 200, `flood: ${answered} of 200 answered`);
    const hold = latest('LOCAL_POSITION_NED');
    check(hold && hold.z < -2.0 && hold.z > -6.0, `holding altitude through the flood: z ${hold && hold.z.toFixed(2)}`);

    // NAV_LAND (param7 NaN: here): the land action to touchdown, then disarm; no failsafe.
    mark = got.length;
    command(21, [0, 0, 0, NaN, NaN, NaN, NaN]);
    check((await ackOf(21)).data.result === ACCEPTED, 'NAV_LAND accepted');
    link.cursor = mark;
    await waitFor((f) => f.name === 'EXTENDED_SYS_STATE' && f.data.landedState === ON_GROUND, 30000, 'landed by NAV_LAND');
    await waitFor((f) => f.name === 'HEARTBEAT' && (f.data.baseMode & 128) === 0, 10000, 'disarmed after NAV_LAND');
    const touched = latest('LOCAL_POSITION_NED');
    check(touched && touched.z > -0.5, `NAV_LAND on the ground: z ${touched && touched.z.toFixed(2)}`);
    const said = got.slice(mark).filter((f) => f.name === 'STATUSTEXT').map((f) => f.data.text);
    check(!said.some((t) => /failsafe/.test(t)), `NAV_LAND without a failsafe: ${said.join(' | ')}`);
    mark = got.length;
    command(21, [0, 0, 0, NaN, NaN, NaN, NaN]);
    check((await ackOf(21)).data.result === DENIED, 'NAV_LAND disarmed refused');

    // Armed again and climbing, the ground station goes silent: RC-loss failsafe, landing, disarm.
    throttle = 0;
    await sleep(300);
    armed = false;
    for (let i = 0; i < 20 && !armed; i++) {
      command(400, [1]);
      armed = (await ackOf(400)).data.result === ACCEPTED;
      if (!armed) await sleep(250);
    }
    check(armed, 'armed again');
    throttle = 0.85;
    await waitFor((f) => f.name === 'LOCAL_POSITION_NED' && f.data.z < -1.5, 20000, 'climb past 1.5 m');
    throttle = 0.5;
    mark = got.length;
    sticksOn = false;
    const fs1 = await waitFor((f) => f.name === 'STATUSTEXT' && /failsafe pilot_link_loss/.test(f.data.text), 10000, 'RC-loss STATUSTEXT');
    console.log(`failsafe: ${fs1.data.text}`);
    await waitFor((f) => f.name === 'EXTENDED_SYS_STATE' && f.data.landedState === ON_GROUND, 40000, 'landed');
    await waitFor((f) => f.name === 'HEARTBEAT' && (f.data.baseMode & 128) === 0, 20000, 'disarmed HEARTBEAT');
    const low = latest('LOCAL_POSITION_NED');
    check(low && low.z > -0.5, `on the ground: z ${low && low.z.toFixed(2)}`);
  } catch (e) {
    check(false, e.message);
  }
  clearInterval(stickTimer);
  simChild.kill('SIGTERM');
  await Promise.all([new Promise((r) => simChild.on('exit', r)), fwChild.stop()]);
  link.close();
  const dl = fwChild.err.match(/canopy-fw: deadline steps=(\d+) late_steps=(\d+)/);
  console.log(dl ? dl[0] : 'no deadline line');
  check(dl && +dl[1] > 1000 && +dl[2] * 100 <= +dl[1], `rate loop deadlines: ${dl && dl[0]}`);
  if (failures() > 0) console.error(fwChild.err.split('\n').slice(-12).join('\n') + '\n' + simErr.split('\n').slice(-5).join('\n'));
  finish();
})();
