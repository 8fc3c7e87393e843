// The ground station the node-mavlink tests share (node-mavlink on NODE_PATH):
//   const gcs = require('./gcs_link');
// check(ok, what) / finish(): the tally every test prints and exits with (0 when nothing failed).
// freePort(): a UDP port on loopback nobody holds now.
// frames(write): a link over any byte stream: feed(bytes) in, every frame from the vehicle decoded
//   in arrival order into `got` ({ name, sysid, compid, t, data }); waitFor(pred, ms, what) looks
//   from `cursor` on (a test may set it back to look again), latest(name), send(message) or
//   send(Class, fields) serialized as MAVLink 2 from 255/190, command(id, [param1, ...]), ackOf(id);
//   onFrame(f), when set, sees each frame as it comes.
// udp(vehPort, gcsPort): frames() over a UDP socket bound to gcsPort (0: any), sending to vehPort;
//   port is the bound one, raw(bytes) sends a datagram as it is, close().
// fw(path, link, args): canopy-fw on a local bus of its own, its MAVLink to `link`; err holds its
//   stderr, summary() its `canopy-fw: mavlink ...` counter line, stop() ends it (SIGTERM), waits
//   and removes the bus file from /dev/shm.
'use strict';
const { spawn } = require('child_process');
const dgram = require('dgram');
const fs = require('fs');
const mav = require('node-mavlink');

const REGISTRY = { ...mav.minimal.REGISTRY, ...mav.common.REGISTRY, ...mav.standard.REGISTRY };
const GCS_SYSID = 255;
const GCS_COMPID = 190;     // MAV_COMP_ID_MISSIONPLANNER
const VEHICLE = { targetSystem: 1, targetComponent: 1 };
const ACK_MS = 5000;

let passed = 0;
let failed = 0;
function check(ok, what) {
  if (ok) passed++; else { failed++; console.error('FAIL: ' + what); }
  return ok;
}
function finish() {
  console.log(`${passed} passed, ${failed} failed`);
  process.exit(failed === 0 ? 0 : 1);
}
const failures = () => failed;
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

function freePort() {
  return new Promise((resolve) => {
    const s = dgram.createSocket('udp4');
    s.bind(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}

function frames(write) {
  const link = { got: [], cursor: 0, proto: new mav.MavLinkProtocolV2(GCS_SYSID, GCS_COMPID), seq: 0 };
  let wake = () => {};
  const splitter = new mav.MavLinkPacketSplitter();
  splitter.pipe(new mav.MavLinkPacketParser()).on('data', (p) => {
    const clazz = REGISTRY[p.header.msgid];
    if (clazz) {
      const f = { name: clazz.MSG_NAME, sysid: p.header.sysid, compid: p.header.compid, t: Date.now(),
                  data: p.protocol.data(p.payload, clazz) };
      link.got.push(f);
      if (link.onFrame) link.onFrame(f);
    }
    wake();
  });
  link.feed = (bytes) => splitter.write(bytes);
  link.waitFor = (pred, ms, what) => new Promise((resolve, reject) => {
    const timer = setTimeout(() => { wake = () => {}; reject(new Error(`timed out after ${ms} ms waiting for ${what}`)); }, ms);
    const look = () => {
      for (; link.cursor < link.got.length; link.cursor++) {
        if (pred(link.got[link.cursor])) {
          clearTimeout(timer);
          wake = () => {};
          resolve(link.got[link.cursor++]);
          return;
        }
      }
    };
    wake = look;
    look();
  });
  link.latest = (name) => {
    for (let i = link.got.length - 1; i >= 0; i--) if (link.got[i].name === name) return link.got[i].data;
    return null;
  };
  link.send = (msg, fields) => {
    const m = typeof msg === 'function' ? Object.assign(new msg(), fields) : msg;
    return write(link.proto.serialize(m, link.seq++ & 255));
  };
  link.command = (cmd, params = []) => {
    const c = Object.assign(new mav.common.CommandLong(), VEHICLE, { command: cmd });
    params.forEach((v, i) => { c[`_param${i + 1}`] = v; });
    link.send(c);
  };
  link.ackOf = (cmd, ms = ACK_MS) =>
    link.waitFor((f) => f.name === 'COMMAND_ACK' && f.data.command === cmd, ms, `COMMAND_ACK ${cmd}`);
  return link;
}

async function udp(vehPort, gcsPort = 0) {
  const sock = dgram.createSocket('udp4');
  await new Promise((r) => sock.bind(gcsPort, '127.0.0.1', r));
  const raw = (bytes) => sock.send(bytes, vehPort, '127.0.0.1');
  const link = frames(raw);
  sock.on('message', (m) => link.feed(m));
  link.raw = raw;
  link.port = sock.address().port;
  link.vehPort = vehPort;
  link.close = () => sock.close();
  return link;
}

function fw(path, link, args = [], stdio = ['ignore', 'pipe', 'pipe']) {
  const bus = `gcs-${process.pid}`;
  const child = spawn(path, ['--bus', `local:${bus}`, '--mavlink', `udp:${link.vehPort}:127.0.0.1:${link.port}`, ...args],
                      { stdio });
  child.bus = bus;
  child.err = '';
  child.stderr.on('data', (d) => { child.err += d; });
  const exited = new Promise((r) => child.on('exit', r));
  child.stop = async () => {
    child.kill('SIGTERM');
    await exited;
    try { fs.unlinkSync(`/dev/shm/canopy-bus-${bus}`); } catch (e) { /* already gone */ }
  };
  child.summary = () => (child.err.match(/canopy-fw: mavlink frames_in=.*/) || [''])[0];
  return child;
}

module.exports = { mav, VEHICLE, check, finish, failures, sleep, freePort, frames, udp, fw };
