// firmware/mavlink against node-mavlink (npm, 2.3.x), a MAVLink implementation no one here wrote.
//   node node_interop.js <mavlink-codec-check>       (node-mavlink on NODE_PATH)
// Direction 1: every frame `mavlink-codec-check encode` packs is split, CRC-checked and decoded by
//   node-mavlink, and each field node-mavlink knows equals the value the tool packed.
// Direction 2: node-mavlink serialises the same values (v2, v1 and signed v2) and the tool's parser
//   must return every frame with the same values, with garbage between frames and no drops.
// Signing: node-mavlink verifies the tool's signatures; the tool verifies node-mavlink's and
//   refuses one with a flipped signature byte.
'use strict';
const { execFileSync } = require('child_process');
const { PassThrough } = require('stream');
const mav = require('node-mavlink');

const tool = process.argv[2];
if (!tool) {
  console.error('usage: node node_interop.js <mavlink-codec-check>');
  process.exit(2);
}
const REGISTRY = { ...mav.minimal.REGISTRY, ...mav.common.REGISTRY, ...mav.standard.REGISTRY };
const KEY = mav.MavLinkPacketSignature.key('canopy interop');   // sha256 of the passphrase

let passed = 0;
let failed = 0;
function check(ok, what) {
  if (ok) {
    passed++;
  } else {
    failed++;
    console.error('FAIL: ' + what);
  }
}

function runTool(args, input) {
  return execFileSync(tool, args, { input: input || '', encoding: 'utf8', maxBuffer: 1 << 24 })
    .trim().split('\n').filter((l) => l.length > 0);
}

// node-mavlink's own stream pipeline: splitter (finds frames, checks the CRC) then parser.
function nodeParse(buffer) {
  return new Promise((resolve) => {
    const packets = [];
    const input = new PassThrough();
    const splitter = new mav.MavLinkPacketSplitter();
    const stream = input.pipe(splitter).pipe(new mav.MavLinkPacketParser());
    stream.on('data', (p) => packets.push(p));
    stream.on('end', () => resolve({ packets, splitter }));
    input.end(buffer);
  });
}

function sameValue(field, ours, theirs) {
  if (field.type === 'char[]') return ours === theirs;
  if (field.type.endsWith('[]')) {
    if (!Array.isArray(ours) || theirs.length !== ours.length) return false;
    return ours.every((v, i) => String(v) === String(theirs[i]));
  }
  return String(ours) === String(theirs);
}

function isZero(field, v) {
  if (field.type === 'char[]') return v === '';
  if (field.type.endsWith('[]')) return v.every((x) => Number(x) === 0);
  return Number(v) === 0;
}

// Our JSON value -> what node-mavlink's serializers want.
function toNode(field, v) {
  const is64 = field.type.startsWith('uint64_t') || field.type.startsWith('int64_t');
  if (field.type.endsWith('[]') && field.type !== 'char[]') return v.map((x) => (is64 ? BigInt(x) : Number(x)));
  if (is64) return BigInt(v);
  return field.type === 'char[]' ? v : Number(v);
}

async function ourFramesInNode(lines, signed) {
  for (const line of lines) {
    const sp = line.indexOf(' ');
    const hex = line.slice(0, sp);
    const expect = JSON.parse(line.slice(sp + 1));
    const { packets, splitter } = await nodeParse(Buffer.from(hex, 'hex'));
    check(packets.length === 1 && splitter.validPackages === 1,
      `${expect.name}: node-mavlink accepted ${packets.length} frames (invalid ${splitter.invalidPackages}, unknown ${splitter.unknownPackagesCount})`);
    if (packets.length !== 1) continue;
    const p = packets[0];
    const clazz = REGISTRY[p.header.msgid];
    check(clazz && clazz.MSG_NAME === expect.name, `${expect.name}: node-mavlink calls id ${p.header.msgid} ${clazz && clazz.MSG_NAME}`);
    if (!clazz) continue;
    const data = p.protocol.data(p.payload, clazz);
    for (const field of clazz.FIELDS) {
      const ours = expect.fields[field.source];
      if (ours === undefined) {
        check(isZero(field, data[field.name]), `${expect.name}.${field.source}: a field we do not know decoded non-zero`);
      } else {
        check(sameValue(field, ours, data[field.name]),
          `${expect.name}.${field.source}: node-mavlink read ${data[field.name]}, we packed ${JSON.stringify(ours)}`);
      }
    }
    if (signed) {
      check(p.signature !== null && p.signature.matches(KEY), `${expect.name}: node-mavlink refused our signature`);
      check(p.signature !== null && !p.signature.matches(mav.MavLinkPacketSignature.key('another key')),
        `${expect.name}: node-mavlink accepted our signature under another key`);
    }
  }
}

function nodeFrames(expects, how) {
  const out = [];
  let seq = 0;
  let time = Date.UTC(2026, 0, 1);
  for (const e of expects) {
    const clazz = REGISTRY[e.id];
    const msg = new clazz();
    for (const field of clazz.FIELDS) {
      if (e.fields[field.source] !== undefined) msg[field.name] = toNode(field, e.fields[field.source]);
    }
    if (how === 'v1') {
      out.push(new mav.MavLinkProtocolV1(200, 190).serialize(msg, seq++ & 255));
    } else if (how === 'v2') {
      out.push(new mav.MavLinkProtocolV2(200, 190).serialize(msg, seq++ & 255));
    } else {
      const proto = new mav.MavLinkProtocolV2(200, 190, mav.MavLinkProtocolV2.IFLAG_SIGNED);
      out.push(proto.sign(proto.serialize(msg, seq++ & 255), 2, KEY, time++));
    }
  }
  return out;
}

function nodeFramesInOurs(expects, how) {
  const frames = nodeFrames(expects, how);
  // Garbage between frames (no STX bytes in it), half a frame's worth on one line.
  const text = frames.map((b) => b.toString('hex') + '\ndeadbeef00').join('\n') + '\n';
  const args = how === 'signed' ? ['decode', '--key', KEY.toString('hex')] : ['decode'];
  const lines = runTool(args, text);
  const stats = JSON.parse(lines.pop()).stats;
  check(lines.length === expects.length, `${how}: our parser returned ${lines.length} of ${expects.length} frames`);
  const drops = Object.entries(stats).filter(([k, v]) => k !== 'frames' && k !== 'garbage_bytes' && v !== 0);
  check(drops.length === 0, `${how}: our parser dropped frames: ${JSON.stringify(stats)}`);
  check(stats.garbage_bytes === 5 * expects.length, `${how}: garbage bytes ${stats.garbage_bytes}`);
  for (let i = 0; i < Math.min(lines.length, expects.length); i++) {
    const got = JSON.parse(lines[i]);
    const e = expects[i];
    check(got.name === e.name && got.sysid === 200 && got.compid === 190, `${how}: frame ${i} is ${got.name} from ${got.sysid}/${got.compid}, sent ${e.name}`);
    check(got.version === (how === 'v1' ? 1 : 2) && got.signed === (how === 'signed'), `${how}: ${e.name} version/signed flags`);
    const clazz = REGISTRY[e.id];
    const known = new Set(clazz.FIELDS.map((f) => f.source));
    for (const [name, value] of Object.entries(e.fields)) {
      const field = clazz.FIELDS.find((f) => f.source === name);
      if (!known.has(name)) {
        check(Number(got.fields[name]) === 0 || (Array.isArray(got.fields[name]) && got.fields[name].every((x) => Number(x) === 0)),
          `${how}: ${e.name}.${name} (not in node-mavlink's mappings) must arrive as zero`);
      } else {
        check(sameValue(field, value, got.fields[name]),
          `${how}: ${e.name}.${name}: we read ${JSON.stringify(got.fields[name])}, node-mavlink packed ${JSON.stringify(value)}`);
      }
    }
  }
}

function tamperedSignatureIsRefused(expects) {
  const [frame] = nodeFrames(expects.slice(0, 1), 'signed');
  frame[frame.length - 1] ^= 0x01;
  const lines = runTool(['decode', '--key', KEY.toString('hex')], frame.toString('hex') + '\n');
  const stats = JSON.parse(lines.pop()).stats;
  check(lines.length === 0 && stats.bad_signature === 1, `tampered node-mavlink signature: ${JSON.stringify(stats)}`);
}

(async () => {
  const plain = runTool(['encode', '--seed', '7']);
  const expects = plain.map((l) => JSON.parse(l.slice(l.indexOf(' ') + 1)));
  check(expects.length === 38, `the tool packs ${expects.length} messages, expected 38`);
  for (const e of expects) check(REGISTRY[e.id] !== undefined, `node-mavlink has no message ${e.id} (${e.name})`);
  await ourFramesInNode(plain, false);
  await ourFramesInNode(runTool(['encode', '--seed', '8', '--key', KEY.toString('hex')]), true);
  nodeFramesInOurs(expects, 'v2');
  nodeFramesInOurs(expects, 'v1');
  nodeFramesInOurs(expects, 'signed');
  tamperedSignatureIsRefused(expects);
  console.log(`node-mavlink ${require('node-mavlink/package.json').version}, mavlink-mappings ${require('mavlink-mappings/package.json').version}`);
  console.log(`${passed} passed, ${failed} failed`);
  process.exit(failed === 0 ? 0 : 1);
})().catch((e) => {
  console.error(e);
  process.exit(1);
});
