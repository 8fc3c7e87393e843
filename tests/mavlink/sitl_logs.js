// MAVLink log download against the file on disk, with node-mavlink as the ground station:
//   node sitl_logs.js <canopy> <canopy-fw> <mission> <work dir> [<@foxglove/ulog npm dir>]
// `canopy run` flies the mission with --ulog WORK/logs/flight.ulg and lands; then canopy-fw
// (idle on its bus, --ulog WORK/logs/current.ulg, so it writes a log of its own) serves the
// folder: LOG_REQUEST_LIST lists flight.ulg and never current.ulg, LOG_REQUEST_DATA (the whole
// log, gaps asked for again as QGroundControl does) gives flight.ulg byte for byte, a bad id and
// an offset past the end get LOG_DATA count 0 (the bad id a STATUSTEXT too), @foxglove/ulog
// parses the download (when tests/ulog installed it), LOG_ERASE leaves only the log being written.
'use strict';
const { spawnSync } = require('child_process');
const fs = require('fs');
const path = require('path');
const { mav, VEHICLE, check, finish, failures, freePort, udp, fw } = require('./gcs_link');

const [canopy, fwPath, mission, work, ulogNpm] = process.argv.slice(2);
const TO_END = 0xFFFFFFFF;
const CHUNK = 90;

(async () => {
  const logs = path.join(work, 'logs');
  fs.rmSync(work, { recursive: true, force: true });
  fs.mkdirSync(logs, { recursive: true });
  const flightLog = path.join(logs, 'flight.ulg');
  const fly = spawnSync(canopy, ['run', '--script', mission, '--json', path.join(work, 'flight.json'),
    '--ulog', flightLog, '--mavlink', 'off', '--quiet'], { encoding: 'utf8', timeout: 120000 });
  if (fly.status !== 0 || !fs.existsSync(flightLog)) {
    console.error(`FAIL: canopy run exited ${fly.status}: ${fly.stderr}${fly.stdout}`);
    process.exit(1);
  }
  const onDisk = fs.readFileSync(flightLog);
  const summary = JSON.parse(fs.readFileSync(path.join(work, 'flight.json'), 'utf8'));
  check(summary.ok && summary.max_altitude_m > 1.5 && summary.final_on_ground && !summary.motors_running_at_end,
    `the flight: ok ${summary.ok}, max altitude ${summary.max_altitude_m} m, on ground ${summary.final_on_ground}`);
  console.log(`flew ${mission} (${summary.airborne_time_s} s airborne, landed): ${onDisk.length} B of ULog`);

  const link = await udp(await freePort());
  const { waitFor } = link;
  const send = (clazz, fields) => link.send(clazz, { ...VEHICLE, ...fields });
  const requestData = (id, ofs, count) => {
    send(mav.common.LogRequestData, { id, ofs, count });
  };
  const listLogs = async () => {
    send(mav.common.LogRequestList, { start: 0, end: 0xFFFF });
    const entries = [];
    for (;;) {
      const e = await waitFor((f) => f.name === 'LOG_ENTRY', 5000, 'LOG_ENTRY');
      if (e.data.numLogs === 0) return entries;
      entries.push(e.data);
      if (entries.length === e.data.numLogs) return entries;
    }
  };

  const current = path.join(logs, 'current.ulg');
  const child = fw(fwPath, link, ['--console', 'none', '--ulog', current]);
  try {
    await waitFor((f) => f.name === 'HEARTBEAT', 10000, 'HEARTBEAT');
    check(fs.existsSync(current), 'canopy-fw did not create its own log');
    const entries = await listLogs();
    check(entries.length === 1, `LOG_ENTRY count ${entries.length}: the flight's log only, not the one being written`);
    const e = entries[0] || { id: 0, size: -1, timeUtc: 0 };
    check(e.size === onDisk.length, `LOG_ENTRY size ${e.size}, file ${onDisk.length}`);
    const mtime = Math.floor(fs.statSync(flightLog).mtimeMs / 1000);
    check(Math.abs(e.timeUtc - mtime) <= 1, `LOG_ENTRY time_utc ${e.timeUtc}, file mtime ${mtime}`);

    // The whole log; what UDP or the queue lost is asked for again, from the first gap.
    const buf = Buffer.alloc(e.size);
    const have = new Uint8Array(Math.ceil(e.size / CHUNK));
    let missing = have.length;
    let requests = 0;
    const t0 = Date.now();
    requestData(e.id, 0, TO_END);
    while (missing > 0 && Date.now() - t0 < 60000) {
      let d;
      try {
        d = await waitFor((f) => f.name === 'LOG_DATA', 500, 'LOG_DATA');
      } catch (x) {
        const gap = have.indexOf(0);
        let end = gap;
        while (end < have.length && !have[end]) end++;
        requestData(e.id, gap * CHUNK, (end - gap) * CHUNK);
        requests++;
        continue;
      }
      const { ofs, count, data } = d.data;
      if (d.data.id !== e.id || count === 0) continue;
      if (ofs % CHUNK !== 0 || count > CHUNK || ofs + count > e.size) { check(false, `LOG_DATA ofs ${ofs} count ${count}`); continue; }
      Buffer.from(data.slice(0, count)).copy(buf, ofs);
      if (!have[ofs / CHUNK]) { have[ofs / CHUNK] = 1; missing--; }
    }
    const secs = (Date.now() - t0) / 1000;
    console.log(`downloaded ${e.size} B in ${secs.toFixed(1)} s (${(e.size / 1024 / secs).toFixed(0)} KiB/s), ${requests} gap requests`);
    check(missing === 0, `${missing} chunks never came`);
    check(buf.equals(onDisk), 'the downloaded log differs from the file on disk');
    send(mav.common.LogRequestEnd);

    // Past the end and a bad id: LOG_DATA count 0; the bad id is said.
    requestData(e.id, e.size + 1000, CHUNK);
    const past = await waitFor((f) => f.name === 'LOG_DATA' && f.data.ofs === e.size + 1000, 5000, 'LOG_DATA past the end');
    check(past.data.count === 0, `past the end: count ${past.data.count}`);
    const from = link.cursor;
    requestData(42, 0, CHUNK);
    const bad = await waitFor((f) => f.name === 'LOG_DATA' && f.data.id === 42, 5000, 'LOG_DATA for id 42');
    check(bad.data.count === 0, `bad id: count ${bad.data.count}`);
    link.cursor = from;   // the STATUSTEXT comes first
    const why = await waitFor((f) => f.name === 'STATUSTEXT' && /no log id 42/.test(f.data.text), 5000, 'STATUSTEXT for id 42');
    console.log(`bad id: ${why.data.text}`);

    // The download as a ULog reader no one here wrote sees it.
    const fox = ulogNpm && path.join(ulogNpm, 'node_modules/@foxglove/ulog');
    if (fox && fs.existsSync(path.join(fox, 'package.json'))) {
      const { ULog } = require(fox);
      const { FileReader } = require(path.join(fox, 'node.js'));
      const copy = path.join(work, 'downloaded.ulg');
      fs.writeFileSync(copy, buf);
      const ulog = new ULog(new FileReader(copy));
      await ulog.open();
      const topics = [...ulog.subscriptions.values()].map((s) => s.name);
      const counts = ulog.dataMessageCounts();
      const total = [...counts.values()].reduce((a, b) => a + b, 0);
      check(ulog.header && ulog.header.version === 1 && topics.length > 0 && total > 0,
        `@foxglove/ulog: version ${ulog.header && ulog.header.version}, ${topics.length} topics, ${total} messages`);
      console.log(`@foxglove/ulog reads the download: ${topics.length} topics, ${total} data messages`);
    } else {
      console.log(`note: @foxglove/ulog is not installed in ${ulogNpm || '(no folder given)'}; the byte comparison stands alone`);
    }

    // LOG_ERASE (disarmed): the flight's log goes, the one being written stays.
    send(mav.common.LogErase);
    await waitFor((f) => f.name === 'STATUSTEXT' && /log erase/.test(f.data.text), 5000, 'STATUSTEXT for LOG_ERASE');
    check(!fs.existsSync(flightLog), 'flight.ulg still there after LOG_ERASE');
    check(fs.existsSync(current), 'LOG_ERASE removed the log being written');
    check((await listLogs()).length === 0, 'logs listed after LOG_ERASE');
  } catch (x) {
    check(false, x.message);
  }
  await child.stop();
  link.close();
  const line = child.summary();
  check(/log_data=[1-9]/.test(line) && / log_refused=2 /.test(line), `firmware's counters: ${line}`);
  if (failures() > 0) console.error(child.err.split('\n').slice(-15).join('\n'));
  finish();
})();
