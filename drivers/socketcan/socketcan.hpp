// socketcan: opens the bus named by `--bus` as a hal::CanBus: a kernel SocketCAN raw socket
// (vcan0, can0; CAN FD, 29-bit IDs, non-blocking) or `local:NAME`, a userspace shared-memory
// broadcast ring in /dev/shm for machines without AF_CAN. Also per-type bus-load accounting.
// Host/Linux only (POSIX); no exceptions. Allocates only in open_bus(); send/receive never do.
// One handle per thread: a handle is not safe to share between threads without a lock.
// Local-bus waits busy-poll before they sleep, and may move the waiting thread off a CPU it
// shares with its lockstep peer (BusOptions::separate_from_peer); nothing else about the process.
//
// Typical use (each process: simulator, firmware SITL board, tools):
//   auto bus = socketcan::open_bus(flag_value);         // "vcan0" or "local:sim"
//   if (!bus) { fprintf(stderr, "%s\n", bus.error().what()); return 1; }
//   printf("bus: %s\n", (*bus)->describe());             // which bus is in use, printed
//   (*bus)->send_many(frames);                           // or send(frame)
//   if ((*bus)->wait_readable(timeout_us)) while ((*bus)->receive(f) == CanStatus::kOk) ...
//   (*bus)->load().format(window_us, text);              // bus load per data type
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string_view>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::socketcan {

enum class BusErrorCode : uint8_t {
  kUnknownSpec,        // not "local:NAME" and not an interface name
  kBadName,            // local bus NAME has characters other than [A-Za-z0-9_.-] or is too long
  kNoKernelCan,        // socket(AF_CAN) failed with EAFNOSUPPORT
  kInterfaceMissing,   // no such network interface
  kNoFd,               // interface or kernel cannot do CAN FD (and FD was required)
  kSystem,             // another system call failed (errno text in the message)
  kShmIncompatible,    // /dev/shm segment exists but was made by another layout/version
};

struct BusError {
  BusErrorCode code = BusErrorCode::kSystem;
  std::array<char, 256> message{};     // one line naming the problem and what to do
  const char* what() const { return message.data(); }
};

// Bit rates for bus-load accounting (what a real bus would be configured to).
struct Bitrate {
  uint32_t nominal_bps = 1'000'000;    // arbitration phase (and classic frames)
  uint32_t data_bps = 5'000'000;       // CAN FD data phase (bit-rate switch)
};

// Time a frame occupies the wire, in nanoseconds, for the given bit rates. Counts every field
// of an extended-ID frame (classic: SOF..IFS; FD: arbitration at nominal rate, ESI..CRC at data
// rate) plus worst-case bit stuffing (one stuff bit per 4 bits of the stuffed region, and CAN
// FD's fixed stuff bits), so the figure is an upper bound a budget can rely on.
uint64_t frame_wire_ns(const hal::CanFrame& frame, const Bitrate& rate);
uint32_t frame_wire_bits(const hal::CanFrame& frame);   // same, as bits at nominal-equivalent

// Bus load per DroneCAN data type ID (the ID's bits 23..8), frames seen in both directions.
class BusLoad {
 public:
  static constexpr std::size_t kMaxTypes = 32;   // further IDs are pooled under "other"
  struct Entry {
    uint16_t data_type_id = 0;
    uint64_t frames = 0;
    uint64_t bytes = 0;
    uint64_t wire_ns = 0;
  };
  void set_bitrate(const Bitrate& rate) { rate_ = rate; }
  const Bitrate& bitrate() const { return rate_; }
  void record(const hal::CanFrame& frame);
  void reset();
  std::span<const Entry> entries() const { return {entries_.data(), used_}; }
  const Entry& other() const { return other_; }
  uint64_t total_wire_ns() const;
  // Fraction of the wire busy over a window of `window_us` (0..1+; > 1 means over budget).
  double load(uint64_t window_us) const;
  // Human-readable table: one line per type ("1003 uavcan.equipment.ahrs.RawIMU 1000 fr/s
  // 12.3 %") and a total line; NUL-terminated, truncated to fit. Returns characters written.
  std::size_t format(uint64_t window_us, std::span<char> out) const;

 private:
  Bitrate rate_{};
  std::array<Entry, kMaxTypes> entries_{};
  std::size_t used_ = 0;
  Entry other_{};
};

// How wait_readable() calls ended (local bus; the kernel bus reports zeros). A lockstep peer on
// its own core is answered in the busy phase, with no system call on either side.
struct WaitStats {
  uint64_t waits = 0;         // wait_readable() calls
  uint64_t ready = 0;         // a frame was already there
  uint64_t busy_hits = 0;     // seen while busy-polling (no syscall)
  uint64_t yield_hits = 0;    // seen while polling with sched_yield()
  uint64_t sleeps = 0;        // went to sleep on the futex
  uint64_t timeouts = 0;      // slept until the timeout, nothing came
  uint64_t waited_us = 0;     // wall time spent in wait_readable() when no frame was there
  int32_t left_cpu = -1;      // separate_from_peer moved this thread off this CPU (-1: never)
};

// A hal::CanBus with blocking wait and accounting. Every frame sent or received is recorded in
// load(). Received frames get timestamp_us = CLOCK_MONOTONIC microseconds at receive.
// SocketCAN receive() drains the socket with recvmmsg() into a 32-frame buffer, so a burst
// costs one syscall, not one per frame (this matters most under UML, where syscalls are slow).
class Bus : public hal::CanBus {
 public:
  // Waits until receive() would return a frame, up to timeout_us. True if one is ready.
  virtual bool wait_readable(uint32_t timeout_us) = 0;
  // Blocking receive: a frame if one arrives within timeout_us, else kNoData.
  hal::CanStatus receive_wait(hal::CanFrame& out, uint32_t timeout_us) {
    const hal::CanStatus st = receive(out);
    if (st != hal::CanStatus::kNoData || !wait_readable(timeout_us)) return st;
    return receive(out);
  }
  // Sends frames in order; returns how many were sent (stops at the first that is not kOk).
  // SocketCAN batches them into sendmmsg() calls (one syscall per up to 32 frames).
  virtual std::size_t send_many(std::span<const hal::CanFrame> frames) {
    std::size_t n = 0;
    while (n < frames.size() && send(frames[n]) == hal::CanStatus::kOk) ++n;
    return n;
  }
  // Counters of the waits so far (this handle).
  virtual WaitStats wait_stats() const { return {}; }
  // "socketcan vcan0 (kernel, CAN FD)" / "local:sim (userspace shared-memory bus, CAN FD)".
  virtual const char* describe() const = 0;
  // Frames this reader missed because it fell behind (local bus) or the kernel dropped
  // (SocketCAN: SO_RXQ_OVFL is not read; always 0 there).
  virtual uint64_t lost_frames() const = 0;
  // Frames received but not delivered: non-extended IDs, RTR and error frames (SocketCAN).
  virtual uint64_t ignored_frames() const = 0;
  BusLoad& load() { return load_; }
  const BusLoad& load() const { return load_; }
  // Duplicate node IDs: a frame received from another sender with a DroneCAN source node ID
  // (ID bits 6..0, not 0 = anonymous) that this handle has sent from means a second process
  // claims that node (two simulators, two firmwares on one bus); frames_from_own_nodes counts
  // them. duplicate_node() is the first such node ID (0 while none) that this handle must give
  // up: on the local bus only when the other sender joined the bus before this handle (the
  // newcomer is refused, the first user flies on); on a kernel bus, where join order is unknown,
  // always. Neither bus echoes a handle's own frames, so a handle never trips it by itself.
  uint8_t duplicate_node() const { return duplicate_node_; }
  uint64_t frames_from_own_nodes() const { return frames_from_own_nodes_; }

 protected:
  void note_sent(const hal::CanFrame& f) {
    load_.record(f);
    const uint32_t node = f.id & kNodeIdMask;
    own_nodes_[node / 64] |= uint64_t{1} << (node % 64);
  }
  // from_earlier_peer: the sender was on the bus before this handle (unknown: true).
  void note_received(const hal::CanFrame& f, bool from_earlier_peer = true) {
    load_.record(f);
    const uint32_t node = f.id & kNodeIdMask;
    if (node == 0 || (own_nodes_[node / 64] & (uint64_t{1} << (node % 64))) == 0) return;
    ++frames_from_own_nodes_;
    if (from_earlier_peer && duplicate_node_ == 0) duplicate_node_ = static_cast<uint8_t>(node);
  }
  BusLoad load_;

 private:
  static constexpr uint32_t kNodeIdMask = 0x7F;
  std::array<uint64_t, 2> own_nodes_{};   // bit n: sent a frame from node n
  uint8_t duplicate_node_ = 0;
  uint64_t frames_from_own_nodes_ = 0;
};

using BusHandle = std::shared_ptr<Bus>;

struct BusOptions {
  Bitrate bitrate{};
  bool require_fd = true;            // kernel bus: fail with kNoFd on a classic-only interface
  uint32_t local_capacity = 4096;    // local bus ring slots (power of two, >= 16) when creating
  // Local bus wait_readable(), in three phases: busy-poll the ring (PAUSE, no syscall) for up to
  // busy_spin_us (adaptive: shrinks while the peer does not answer within it, e.g. because it
  // shares this core), then poll with sched_yield() for spin_us, then sleep on a futex.
  uint32_t busy_spin_us = 50;
  uint32_t spin_us = 20;
  // Local bus: when frames keep arriving only after this thread yields, from a sender on this
  // same CPU (two lockstep processes sharing one core: a context switch per hand-over), the
  // waiting thread removes that CPU from its own affinity mask, once, if another CPU remains.
  bool separate_from_peer = true;
};

// Opens `vcan0` / `can0` (any interface name) or `local:NAME`. The error says what is wrong and
// how to fix it, e.g. "kernel has no CAN support; use --bus local:NAME or run inside UML
// (scripts/uml-vcan)". `local:NAME` creates /dev/shm/canopy-bus-NAME when no one has it, and
// the last handle to close (in whichever process) removes it again (a shared flock() per
// handle); a process killed with its handle open leaves it.
Expected<BusHandle, BusError> open_bus(std::string_view spec, const BusOptions& options = {});

// Removes the shared-memory segment of `local:NAME` (for tests and scripts). True if removed.
// Launchers should call it before starting a fresh session: a process killed inside
// wait_readable() leaves the segment's sleeper count raised, after which every send() makes a
// FUTEX_WAKE syscall (correct, only slower); a process killed in the ~50 ns between claiming a
// slot and publishing it would stall readers at that slot. A new segment clears both.
bool unlink_local_bus(std::string_view name);

// Path of the segment backing local:NAME (e.g. "/dev/shm/canopy-bus-NAME").
std::size_t local_bus_path(std::string_view name, std::span<char> out);

}  // namespace canopy::socketcan
