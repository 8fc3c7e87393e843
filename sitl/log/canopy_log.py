#!/usr/bin/python3
"""canopy log: read PX4 ULog files (.ulg) written by Canopy's logger (or by PX4).

  canopy log info FILE                   topics, counts, rates, duration, dropouts,
                                         parameters (and changes), logged strings
  canopy log csv FILE TOPIC [--out F]    one topic as CSV (stdout unless --out)
  canopy log plot FILE --out DIR         PNGs: attitude, rates, motors, position, network,
                                         with mode/failsafe messages marked

A truncated file (e.g. the logger was killed) is read up to its last whole message, with a
warning; corrupt bytes are skipped to the next SYNC message, with a warning. A file that is
not ULog, a missing file or an unknown topic is an error (exit 1); bad usage exits 2.
Python 3 standard library + numpy (+ matplotlib for plot): Debian's python3-numpy,
python3-matplotlib.
"""
import argparse
import math
import os
import struct
import sys

MAGIC = bytes([0x55, 0x4C, 0x6F, 0x67, 0x01, 0x12, 0x35])
SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])
HEADER_BYTES = 16
MSG_HEADER_BYTES = 3
LEVELS = {ord('0'): 'EMERG', ord('1'): 'ALERT', ord('2'): 'CRIT', ord('3'): 'ERROR',
          ord('4'): 'WARN', ord('5'): 'NOTICE', ord('6'): 'INFO', ord('7'): 'DEBUG'}
# ULog type -> (numpy dtype code, struct code, size)
TYPES = {
    'int8_t': ('i1', 'b', 1), 'uint8_t': ('u1', 'B', 1), 'int16_t': ('<i2', 'h', 2),
    'uint16_t': ('<u2', 'H', 2), 'int32_t': ('<i4', 'i', 4), 'uint32_t': ('<u4', 'I', 4),
    'int64_t': ('<i8', 'q', 8), 'uint64_t': ('<u8', 'Q', 8), 'float': ('<f4', 'f', 4),
    'double': ('<f8', 'd', 8), 'bool': ('u1', '?', 1), 'char': ('S1', 'c', 1),
}
DEFINITION_TYPES = set(b'BFIMPQ')
DATA_TYPES = set(b'ARDLCSOIMPQ')


class LogError(Exception):
    """The file cannot be read at all (not ULog, missing, unreadable)."""


def _parse_field(text):
    """'float[4] q' -> (type, count, name)."""
    parts = text.strip().split(' ')
    if len(parts) != 2:
        raise ValueError("bad field '%s'" % text)
    type_, name = parts
    count = 1
    if '[' in type_:
        if not type_.endswith(']'):
            raise ValueError("bad array type '%s'" % type_)
        type_, n = type_[:-1].split('[', 1)
        count = int(n)
        if count <= 0:
            raise ValueError("bad array length in '%s'" % text)
    return type_, count, name


def _key_value(payload):
    """INFO/PARAMETER body: uint8 key_len, key 'type name', value -> (type, count, name, value)."""
    key_len = payload[0]
    key = payload[1:1 + key_len].decode('ascii', 'replace')
    type_, count, name = _parse_field(key)
    raw = payload[1 + key_len:]
    if type_ == 'char':
        return type_, count, name, raw.decode('utf-8', 'replace')
    if type_ not in TYPES:
        return type_, count, name, raw
    code, size = TYPES[type_][1], TYPES[type_][2]
    if len(raw) < size * count:
        raise ValueError("short value for '%s'" % key)
    vals = struct.unpack('<%d%s' % (count, code), raw[:size * count])
    return type_, count, name, vals[0] if count == 1 else list(vals)


class Topic:
    def __init__(self, name, fields):
        self.name = name
        self.fields = fields          # [(type, count, name)]
        self.size = sum(TYPES[t][2] * c for t, c, _ in fields)
        self.payloads = []

    def dtype(self):
        import numpy as np
        return np.dtype([(n, TYPES[t][0], (c,)) if c > 1 else (n, TYPES[t][0])
                         for t, c, n in self.fields])

    def columns(self):
        """CSV column names (PX4 style q[0]), padding left out."""
        cols = []
        for _, c, n in self.fields:
            if n.startswith('_padding'):
                continue
            cols += [n] if c == 1 else ['%s[%d]' % (n, i) for i in range(c)]
        return cols

    def array(self):
        import numpy as np
        blob = b''.join(self.payloads)
        return np.frombuffer(blob, dtype=self.dtype(), count=len(self.payloads))

    def column(self, name):
        """A column by name: 'x', or 'q[0]' for one element of an array field."""
        a = self.array()
        if '[' in name:
            base, idx = name[:-1].split('[')
            return a[base][:, int(idx)]
        return a[name]


class ULog:
    """Everything in one file. warnings lists what could not be read."""

    def __init__(self, path):
        self.path = path
        self.warnings = []
        self.info = {}
        self.params = {}             # name -> value at start
        self.param_changes = []      # (timestamp_us, name, value)
        self.formats = {}            # name -> [(type, count, name)]
        self.subs = {}               # msg_id -> Topic
        self.skipped = {}            # msg_id -> name of a topic with nested types
        self.topics = {}             # name -> Topic (multi_id 0 only)
        self.logs = []               # (timestamp_us, level, text)
        self.dropouts = []           # (timestamp_us, duration_ms)
        self.start_us = 0
        self.last_us = None
        try:
            with open(path, 'rb') as f:
                data = f.read()
        except OSError as e:
            raise LogError("cannot read %s: %s" % (path, e.strerror or e)) from e
        self.size = len(data)
        self._parse(data)

    def _warn(self, msg):
        self.warnings.append(msg)

    def _parse(self, data):
        if len(data) < HEADER_BYTES or data[:7] != MAGIC:
            raise LogError("%s is not a ULog file (bad or missing header magic)" % self.path)
        self.version = data[7]
        self.start_us = struct.unpack_from('<Q', data, 8)[0]
        pos = HEADER_BYTES
        in_data = False
        end = len(data)
        while pos < end:
            if end - pos < MSG_HEADER_BYTES:
                self._warn("truncated at byte %d: %d trailing bytes of a message header" % (pos, end - pos))
                break
            size, mtype = struct.unpack_from('<HB', data, pos)
            body_at = pos + MSG_HEADER_BYTES
            known = mtype in (DATA_TYPES if in_data else DEFINITION_TYPES | DATA_TYPES)
            # Past the end: a cut-off file, unless the header is garbage (a SYNC follows it).
            if body_at + size > end and known and data.find(SYNC_MAGIC, body_at) < 0:
                self._warn("truncated at byte %d: '%s' message of %d bytes, %d present"
                           % (pos, chr(mtype), size, end - body_at))
                break
            body = data[body_at:body_at + size]
            try:
                if not known:
                    raise ValueError("unknown message type 0x%02x" % mtype)
                if body_at + size > end:
                    raise ValueError("message of %d bytes runs past the end" % size)
                if mtype in b'ARDLCSO':
                    in_data = True
                self._message(mtype, body)
                pos = body_at + size
            except (ValueError, KeyError, struct.error, IndexError) as e:
                nxt = data.find(SYNC_MAGIC, pos + 1)
                if nxt < 0:
                    self._warn("corrupt at byte %d (%s); nothing readable after it" % (pos, e))
                    break
                self._warn("corrupt at byte %d (%s); skipped %d bytes to the next SYNC"
                           % (pos, e, nxt + len(SYNC_MAGIC) - pos))
                pos = nxt + len(SYNC_MAGIC)

    def _message(self, mtype, body):
        c = chr(mtype)
        if c == 'B':
            if len(body) < 40:
                raise ValueError("short FLAG_BITS")
            incompat = body[8:16]
            if any(incompat[1:]) or incompat[0] & ~1:
                raise ValueError("unknown incompatible flags %s" % incompat.hex())
        elif c == 'F':
            text = body.decode('ascii', 'replace')
            name, _, rest = text.partition(':')
            fields = [_parse_field(f) for f in rest.split(';') if f.strip()]
            self.formats[name] = fields
        elif c == 'I':
            _, _, key, value = _key_value(body)
            self.info[key] = value
        elif c == 'M':
            _, _, key, value = _key_value(body[1:])
            self.info[key] = self.info.get(key, '') + value if isinstance(value, str) else value
        elif c in 'PQ':
            _, _, key, value = _key_value(body if c == 'P' else body[1:])
            if self.last_us is None:
                self.params[key] = value
            else:
                self.param_changes.append((self.last_us, key, value))
        elif c == 'A':
            multi_id, msg_id = struct.unpack_from('<BH', body)
            name = body[3:].decode('ascii', 'replace')
            if name not in self.formats:
                raise ValueError("ADD_LOGGED_MSG for undefined format '%s'" % name)
            fields = self.formats[name]
            nested = [t for t, _, _ in fields if t not in TYPES]
            if nested:   # PX4 logs nest structs (esc_status); those topics are left out
                self._warn("topic '%s' uses nested type '%s', not read" % (name, nested[0]))
                self.skipped[msg_id] = name
                return
            topic = Topic(name, fields)
            self.subs[msg_id] = topic
            if multi_id == 0:
                self.topics[name] = topic
        elif c == 'R':
            pass
        elif c == 'D':
            msg_id = struct.unpack_from('<H', body)[0]
            if msg_id in self.skipped:
                return
            topic = self.subs[msg_id] if msg_id in self.subs else None
            if topic is None:
                raise ValueError("DATA for unknown msg_id %d" % msg_id)
            payload = body[2:]
            if len(payload) != topic.size:
                raise ValueError("DATA for '%s' has %d bytes, its format %d" % (topic.name, len(payload), topic.size))
            topic.payloads.append(payload)
            self.last_us = struct.unpack_from('<Q', payload)[0]
        elif c in 'LC':
            level = body[0]
            off = 1 if c == 'L' else 3
            ts = struct.unpack_from('<Q', body, off)[0]
            self.logs.append((ts, LEVELS.get(level, '?'), body[off + 8:].decode('utf-8', 'replace')))
            self.last_us = ts
        elif c == 'S':
            if body[:8] != SYNC_MAGIC:
                raise ValueError("bad SYNC magic")
        elif c == 'O':
            self.dropouts.append((self.last_us or self.start_us, struct.unpack_from('<H', body)[0]))

    def time_range(self):
        ts = []
        for t in self.topics.values():
            if t.payloads:
                a = t.array()['timestamp']
                ts += [int(a[0]), int(a[-1])]
        ts += [l[0] for l in self.logs]
        return (min(ts), max(ts)) if ts else (self.start_us, self.start_us)


def _fmt_value(v):
    if isinstance(v, float):
        return '%.6g' % v
    return str(v)


def cmd_info(log, out):
    t0, t1 = log.time_range()
    p = out.write
    p("file: %s (%d bytes), ULog version %d, logging started at %.6f s\n"
      % (log.path, log.size, log.version, log.start_us * 1e-6))
    p("duration: %.3f s (data from %.3f s to %.3f s)\n" % ((t1 - t0) * 1e-6, t0 * 1e-6, t1 * 1e-6))
    if log.info:
        p("info: %s\n" % ', '.join('%s=%s' % (k, _fmt_value(v)) for k, v in log.info.items()))
    total_ms = sum(d for _, d in log.dropouts)
    p("dropouts: %d (%d ms in total)\n" % (len(log.dropouts), total_ms))
    for ts, d in log.dropouts:
        p("  at %.3f s: %d ms\n" % (ts * 1e-6, d))
    p("topics: %d\n" % len(log.topics))
    p("  %-36s %8s %9s  %s\n" % ('name', 'messages', 'rate Hz', 'fields'))
    for name, t in sorted(log.topics.items()):
        n = len(t.payloads)
        rate = 0.0
        if n > 1:
            ts = t.array()['timestamp']
            span = float(ts[-1] - ts[0]) * 1e-6
            rate = (n - 1) / span if span > 0 else 0.0
        fields = ' '.join(n_ if c == 1 else '%s[%d]' % (n_, c) for _, c, n_ in t.fields
                          if n_ != 'timestamp' and not n_.startswith('_padding'))
        p("  %-36s %8d %9.1f  %s\n" % (name, n, rate, fields))
    p("parameters: %d\n" % len(log.params))
    for k in sorted(log.params):
        p("  %-24s %s\n" % (k, _fmt_value(log.params[k])))
    if log.param_changes:
        p("parameter changes: %d\n" % len(log.param_changes))
        for ts, k, v in log.param_changes:
            p("  %.3f s  %s = %s\n" % (ts * 1e-6, k, _fmt_value(v)))
    p("log messages: %d\n" % len(log.logs))
    for ts, level, text in log.logs:
        p("  %.3f s  %-6s %s\n" % (ts * 1e-6, level, text))
    return 0


def cmd_csv(log, topic, out_path):
    if topic not in log.topics:
        names = ', '.join(sorted(log.topics)) or 'none'
        print("canopy log: error: no topic '%s' in %s (topics: %s)" % (topic, log.path, names), file=sys.stderr)
        return 1
    t = log.topics[topic]
    a = t.array()
    try:
        f = open(out_path, 'w') if out_path else sys.stdout
    except OSError as e:
        print("canopy log: error: cannot write %s: %s" % (out_path, e.strerror), file=sys.stderr)
        return 1
    f.write(','.join(t.columns()) + '\n')
    names = [(n, c) for _, c, n in t.fields if not n.startswith('_padding')]
    for row in a:
        vals = []
        for n, c in names:
            v = row[n]
            items = list(v) if c > 1 else [v]
            for x in items:
                if isinstance(x, (bytes, bytearray)):
                    vals.append(x.decode('ascii', 'replace'))
                elif hasattr(x, 'dtype') and x.dtype.kind == 'f':
                    vals.append(repr(float(x)))
                else:
                    vals.append(str(int(x)))
        f.write(','.join(vals) + '\n')
    if out_path:
        f.close()
        print("wrote %s (%d rows)" % (out_path, len(a)), file=sys.stderr)
    return 0


# ---- plots --------------------------------------------------------------------------------

def _euler(q):
    """(N,4) quaternions w,x,y,z (body to world) -> roll, pitch, yaw in degrees."""
    import numpy as np
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return [np.degrees(v) for v in (roll, pitch, yaw)]


def _find(log, topics, fields):
    """First (topic, field) present among candidates -> (t_seconds, array) or None."""
    for tn in topics:
        t = log.topics.get(tn)
        if t is None or not t.payloads:
            continue
        names = {n for _, _, n in t.fields}
        for fn in fields:
            if fn in names:
                a = t.array()
                return (a['timestamp'].astype('f8') * 1e-6, a[fn].astype('f8'))
    return None


WARN_LEVELS = ('EMERG', 'ALERT', 'CRIT', 'ERROR', 'WARN')
EVENT_MERGE_FRACTION = 0.02   # events closer than this share of the time axis share one label


def _mark_events(ax, log, label):
    """A dashed line per logged string; with label, the strings on the axis (once per group of
    strings too close together to read apart)."""
    if not log.logs:
        return
    lo, hi = ax.get_xlim()
    merge_s = max(hi - lo, 1e-6) * EVENT_MERGE_FRACTION
    groups = []   # [t_s, [texts], warn]
    for ts, level, text in log.logs:
        t = ts * 1e-6
        warn = level in WARN_LEVELS
        ax.axvline(t, color='tab:red' if warn else 'tab:gray', linestyle='--', linewidth=0.8, alpha=0.7)
        if groups and t - groups[-1][0] < merge_s:
            groups[-1][1].append(text)
            groups[-1][2] = groups[-1][2] or warn
        else:
            groups.append([t, [text], warn])
    if not label:
        return
    for t, texts, warn in groups:
        ax.text(t, 0.98, ' ' + '\n '.join(texts), transform=ax.get_xaxis_transform(), rotation=90,
                va='top', ha='left', fontsize=7, color='tab:red' if warn else 'dimgray',
                bbox=dict(facecolor='white', edgecolor='none', alpha=0.7, pad=1), zorder=6)   # above the legend


def cmd_plot(log, out_dir):
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError as e:
        print("canopy log: error: plot needs python3-matplotlib and python3-numpy (%s)" % e, file=sys.stderr)
        return 1
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        print("canopy log: error: cannot create %s: %s" % (out_dir, e.strerror), file=sys.stderr)
        return 1
    written = []
    skipped = []

    def figure(name, rows, title):
        fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(11, 2.4 * rows + 0.6), squeeze=False)
        fig.suptitle('%s: %s' % (os.path.basename(log.path), title))
        return fig, [a[0] for a in axes]

    def save(fig, axes, name):
        for i, ax in enumerate(axes):
            _mark_events(ax, log, label=(i == 0))
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel('time [s]')
        fig.tight_layout(rect=(0, 0, 1, 0.97))   # room for the suptitle
        path = os.path.join(out_dir, name)
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    # Attitude vs setpoint (Euler angles from the quaternions).
    att = _find(log, ['vehicle_attitude'], ['q'])
    sp = _find(log, ['attitude_setpoint', 'vehicle_attitude_setpoint'], ['q_d', 'q'])
    if att is not None:
        fig, axes = figure('attitude', 3, 'attitude (estimate vs setpoint)')
        e = _euler(att[1])
        es = _euler(sp[1]) if sp is not None else None
        for i, label in enumerate(('roll', 'pitch', 'yaw')):
            axes[i].plot(att[0], e[i], label='estimate', linewidth=1)
            if es is not None:
                axes[i].plot(sp[0], es[i], label='setpoint', linewidth=1)
            axes[i].set_ylabel(label + ' [deg]')
            axes[i].legend(loc='upper right', fontsize=7)
        save(fig, axes, 'attitude.png')
    else:
        skipped.append('attitude (no vehicle_attitude.q)')

    # Body rates vs setpoint.
    rates = _find(log, ['vehicle_angular_velocity', 'sensor_combined', 'sensor_imu'], ['xyz', 'gyro', 'gyro_rad'])
    if rates is not None:
        fig, axes = figure('rates', 3, 'body rates (measured vs setpoint)')
        rs = log.topics.get('vehicle_rates_setpoint') or log.topics.get('rate_setpoint')
        for i, label in enumerate(('roll', 'pitch', 'yaw')):
            axes[i].plot(rates[0], np.degrees(rates[1][:, i]), label='measured', linewidth=1)
            if rs is not None and rs.payloads and label in {n for _, _, n in rs.fields}:
                a = rs.array()
                axes[i].plot(a['timestamp'] * 1e-6, np.degrees(a[label].astype('f8')), label='setpoint', linewidth=1)
            axes[i].set_ylabel(label + ' rate [deg/s]')
            axes[i].legend(loc='upper right', fontsize=7)
        save(fig, axes, 'rates.png')
    else:
        skipped.append('rates (no vehicle_angular_velocity)')

    motors = _find(log, ['actuator_motors'], ['control', 'output'])
    if motors is not None:
        fig, axes = figure('motors', 1, 'motor outputs')
        used = motors[1].shape[1]
        mt = log.topics['actuator_motors']
        if 'count' in {n for _, _, n in mt.fields}:   # control[] is sized for the largest frame
            used = max(1, min(used, int(mt.array()['count'].max())))
        for i in range(used):
            axes[0].plot(motors[0], motors[1][:, i], label='motor %d' % (i + 1), linewidth=1)
        axes[0].set_ylabel('command [0..1]')
        axes[0].legend(loc='upper right', fontsize=7)
        save(fig, axes, 'motors.png')
    else:
        skipped.append('motors (no actuator_motors)')

    pos = log.topics.get('vehicle_local_position')
    if pos is not None and pos.payloads:
        truth = log.topics.get('vehicle_local_position_groundtruth')
        keys = [k for k in ('x', 'y', 'z', 'vx', 'vy', 'vz') if k in {n for _, _, n in pos.fields}]
        fig, axes = figure('position', len(keys), 'position and velocity (estimate vs truth)')
        a = pos.array()
        ta = truth.array() if truth is not None and truth.payloads else None
        for ax, k in zip(axes, keys):
            ax.plot(a['timestamp'] * 1e-6, a[k], label='estimate', linewidth=1)
            if ta is not None:
                ax.plot(ta['timestamp'] * 1e-6, ta[k], label='truth', linewidth=1)
            ax.set_ylabel(k + (' [m]' if len(k) == 1 else ' [m/s]'))
            ax.legend(loc='upper right', fontsize=7)
        save(fig, axes, 'position.png')
    else:
        skipped.append('position (no vehicle_local_position)')

    net = log.topics.get('network_output')
    if net is not None and net.payloads:
        a = net.array()
        cols = [(n, c) for t_, c, n in net.fields if n != 'timestamp' and not n.startswith('_padding')
                and TYPES[t_][0][-2] == 'f']
        fig, axes = figure('network', len(cols), 'network outputs (one point per inference)')
        for ax, (n, c) in zip(axes, cols):
            v = a[n].reshape(len(a), c)
            for i in range(c):
                ax.plot(a['timestamp'] * 1e-6, v[:, i], marker='.', markersize=2, linewidth=0.8,
                        label=n if c == 1 else '%s[%d]' % (n, i))
            ax.set_ylabel(n)
            ax.legend(loc='upper right', fontsize=7)
        save(fig, axes, 'network.png')
    else:
        skipped.append('network (no network_output)')

    for p in written:
        print(p)
    for s in skipped:
        print("canopy log: note: no plot for %s" % s, file=sys.stderr)
    if not written:
        print("canopy log: error: %s has none of the topics the plots need" % log.path, file=sys.stderr)
        return 1
    return 0


def main(argv):
    ap = argparse.ArgumentParser(prog='canopy log', description='read Canopy/PX4 ULog flight logs')
    sub = ap.add_subparsers(dest='cmd', metavar='info|csv|plot')
    sub.required = True
    p_info = sub.add_parser('info', help='topics, rates, parameters, messages')
    p_info.add_argument('file')
    p_csv = sub.add_parser('csv', help='one topic as CSV')
    p_csv.add_argument('file')
    p_csv.add_argument('topic')
    p_csv.add_argument('--out', help='CSV file (default: standard output)')
    p_plot = sub.add_parser('plot', help='PNG plots of the flight')
    p_plot.add_argument('file')
    p_plot.add_argument('--out', required=True, help='folder for the PNGs')
    args = ap.parse_args(argv)
    try:
        log = ULog(args.file)
    except LogError as e:
        print("canopy log: error: %s" % e, file=sys.stderr)
        return 1
    for w in log.warnings:
        print("canopy log: warning: %s: %s; showing what parses" % (args.file, w), file=sys.stderr)
    if args.cmd == 'info':
        return cmd_info(log, sys.stdout)
    if args.cmd == 'csv':
        return cmd_csv(log, args.topic, args.out)
    return cmd_plot(log, args.out)


if __name__ == '__main__':
    try:
        sys.exit(main(sys.argv[1:]))
    except BrokenPipeError:
        sys.exit(1)
