// socketcan: kernel SocketCAN and the userspace shared-memory bus. See socketcan.hpp.
#include "drivers/socketcan/socketcan.hpp"

#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <linux/futex.h>
#include <net/if.h>
#include <poll.h>
#include <sched.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdarg>
#include <cstdio>
#include <cstddef>
#include <cstring>
#include <new>
#include <type_traits>

#include "firmware/dronecan/dronecan.hpp"

namespace canopy::socketcan {
namespace {

constexpr uint32_t kDtidShift = 8;
constexpr uint32_t kDtidMask = 0xFFFF;
constexpr uint64_t kNsPerSecond = 1'000'000'000ULL;
constexpr uint64_t kNsPerUs = 1000;
constexpr uint64_t kUsPerSecond = 1'000'000ULL;
constexpr std::size_t kMaxLocalName = 64;
constexpr std::size_t kMaxIfName = IFNAMSIZ - 1;
constexpr std::string_view kLocalPrefix = "local:";
constexpr const char* kShmPrefix = "/canopy-bus-";
constexpr uint32_t kMinCapacity = 16;
constexpr uint32_t kMaxCapacity = 1u << 20;
constexpr int kInitWaitMs = 1000;

// Frame field sizes (bits), ISO 11898-1 extended format.
constexpr uint32_t kClassicOverheadBits = 67;       // every non-data bit, SOF..IFS
constexpr uint32_t kClassicStuffedBaseBits = 54;    // SOF..CRC excluding data
constexpr uint32_t kStuffEvery = 4;                 // worst case: 1 stuff bit per 4 bits
constexpr uint32_t kFdArbitrationBits = 36;         // SOF, ID 11, SRR, IDE, ID 18, RRS, FDF, res, BRS
constexpr uint32_t kFdTrailerBits = 13;             // CRC delim, ACK 2, EOF 7, IFS 3
constexpr uint32_t kFdHeaderDataBits = 5;           // ESI + DLC
constexpr uint32_t kFdStuffCountBits = 4;
constexpr uint32_t kFdCrc17Bits = 17;
constexpr uint32_t kFdCrc21Bits = 21;
constexpr std::size_t kFdCrc17MaxBytes = 16;

uint64_t monotonic_us() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * kUsPerSecond + static_cast<uint64_t>(ts.tv_nsec) / kNsPerUs;
}

Unexpected<BusError> fail(BusErrorCode code, const char* fmt, ...) __attribute__((format(printf, 2, 3)));
Unexpected<BusError> fail(BusErrorCode code, const char* fmt, ...) {
  BusError e;
  e.code = code;
  va_list ap;
  va_start(ap, fmt);
  std::vsnprintf(e.message.data(), e.message.size(), fmt, ap);
  va_end(ap);
  return unexpected(e);
}

bool frame_length_ok(const hal::CanFrame& f) {
  return f.fd ? dronecan::is_valid_fd_length(f.len) : f.len <= hal::kCanClassicMaxData;
}

struct FdBits {
  uint32_t nominal;
  uint32_t data;
};
FdBits fd_bits(std::size_t n) {
  const uint32_t data_bits = static_cast<uint32_t>(8 * n);
  const uint32_t crc = n <= kFdCrc17MaxBytes ? kFdCrc17Bits : kFdCrc21Bits;
  const uint32_t fixed_stuff = (kFdStuffCountBits + crc + kStuffEvery - 1) / kStuffEvery;
  const uint32_t dynamic_stuff = (kFdHeaderDataBits + data_bits - 1) / kStuffEvery;
  const uint32_t nominal = kFdArbitrationBits + (kFdArbitrationBits - 1) / kStuffEvery + kFdTrailerBits;
  const uint32_t data = kFdHeaderDataBits + data_bits + dynamic_stuff + kFdStuffCountBits + crc + fixed_stuff;
  return {nominal, data};
}
uint32_t classic_bits(std::size_t n) {
  const uint32_t data_bits = static_cast<uint32_t>(8 * n);
  return data_bits + kClassicOverheadBits + (kClassicStuffedBaseBits + data_bits - 1) / kStuffEvery;
}

// ---- kernel SocketCAN ----------------------------------------------------------------------
class KernelBus final : public Bus {
 public:
  KernelBus(int fd, bool fd_mode, std::string_view ifname) : fd_(fd), fd_mode_(fd_mode) {
    std::snprintf(desc_.data(), desc_.size(), "socketcan %.*s (kernel, %s)",
                  static_cast<int>(ifname.size()), ifname.data(), fd_mode ? "CAN FD" : "classic CAN");
  }
  ~KernelBus() override { ::close(fd_); }
  KernelBus(const KernelBus&) = delete;
  KernelBus& operator=(const KernelBus&) = delete;

  hal::CanStatus send(const hal::CanFrame& f) override {
    if (!frame_length_ok(f) || (f.fd && !fd_mode_)) return hal::CanStatus::kBadFrame;
    canfd_frame out{};
    const std::size_t size = to_kernel(f, out);
    const ssize_t n = ::write(fd_, &out, size);
    if (n == static_cast<ssize_t>(size)) {
      note_sent(f);
      return hal::CanStatus::kOk;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == ENOBUFS)) return hal::CanStatus::kBusy;
    return hal::CanStatus::kFault;
  }

  std::size_t send_many(std::span<const hal::CanFrame> frames) override {
    std::size_t done = 0;
    for (int guard = 0; guard < kMaxBatches && done < frames.size(); ++guard) {
      std::array<canfd_frame, kBatch> out{};
      std::array<iovec, kBatch> iov{};
      std::array<mmsghdr, kBatch> msgs{};
      std::size_t n = 0;
      for (; n < kBatch && done + n < frames.size(); ++n) {
        const hal::CanFrame& f = frames[done + n];
        if (!frame_length_ok(f) || (f.fd && !fd_mode_)) break;
        iov[n].iov_base = &out[n];
        iov[n].iov_len = to_kernel(f, out[n]);
        msgs[n].msg_hdr.msg_iov = &iov[n];
        msgs[n].msg_hdr.msg_iovlen = 1;
      }
      if (n == 0) break;
      const int sent = ::sendmmsg(fd_, msgs.data(), static_cast<unsigned>(n), 0);
      if (sent <= 0) break;
      for (int i = 0; i < sent; ++i) note_sent(frames[done + static_cast<std::size_t>(i)]);
      done += static_cast<std::size_t>(sent);
      if (static_cast<std::size_t>(sent) < n) break;
    }
    return done;
  }

  hal::CanStatus receive(hal::CanFrame& out) override {
    for (int guard = 0; guard < kMaxSkips; ++guard) {
      if (rx_next_ == rx_count_ && !refill()) return rx_fault_ ? hal::CanStatus::kFault : hal::CanStatus::kNoData;
      const canfd_frame& in = rx_[rx_next_];
      const std::size_t len = rx_len_[rx_next_];
      ++rx_next_;
      if (len != CAN_MTU && len != CANFD_MTU) return hal::CanStatus::kFault;
      if ((in.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != CAN_EFF_FLAG) {
        ++ignored_;
        continue;
      }
      out.timestamp_us = rx_time_us_;
      out.id = in.can_id & CAN_EFF_MASK;
      out.fd = len == CANFD_MTU;
      out.len = std::min(in.len, static_cast<uint8_t>(out.fd ? hal::kCanFdMaxData : hal::kCanClassicMaxData));
      std::memcpy(out.data.data(), in.data, out.len);
      note_received(out);
      return hal::CanStatus::kOk;
    }
    return hal::CanStatus::kNoData;
  }

  bool fd_enabled() const override { return fd_mode_; }

  bool wait_readable(uint32_t timeout_us) override {
    if (rx_next_ < rx_count_) return true;
    pollfd p{fd_, POLLIN, 0};
    timespec ts{static_cast<time_t>(timeout_us / kUsPerSecond),
                static_cast<long>((timeout_us % kUsPerSecond) * kNsPerUs)};
    return ::ppoll(&p, 1, &ts, nullptr) > 0 && (p.revents & POLLIN) != 0;
  }
  const char* describe() const override { return desc_.data(); }
  uint64_t lost_frames() const override { return 0; }
  uint64_t ignored_frames() const override { return ignored_; }

 private:
  static std::size_t to_kernel(const hal::CanFrame& f, canfd_frame& out) {
    out.can_id = (f.id & CAN_EFF_MASK) | CAN_EFF_FLAG;
    out.len = f.len;
    std::memcpy(out.data, f.data.data(), f.len);
    if (!f.fd) return CAN_MTU;
    out.flags = CANFD_BRS;
    return CANFD_MTU;
  }

  // Reads every pending frame (up to kBatch) with one recvmmsg(). False if none / error.
  bool refill() {
    rx_next_ = rx_count_ = 0;
    std::array<iovec, kBatch> iov{};
    std::array<mmsghdr, kBatch> msgs{};
    for (std::size_t i = 0; i < kBatch; ++i) {
      iov[i].iov_base = &rx_[i];
      iov[i].iov_len = sizeof(canfd_frame);
      msgs[i].msg_hdr.msg_iov = &iov[i];
      msgs[i].msg_hdr.msg_iovlen = 1;
    }
    const int n = ::recvmmsg(fd_, msgs.data(), static_cast<unsigned>(kBatch), MSG_DONTWAIT, nullptr);
    if (n <= 0) {
      rx_fault_ = n < 0 && errno != EAGAIN && errno != EWOULDBLOCK;
      return false;
    }
    rx_fault_ = false;
    for (int i = 0; i < n; ++i) rx_len_[static_cast<std::size_t>(i)] = msgs[static_cast<std::size_t>(i)].msg_len;
    rx_count_ = static_cast<std::size_t>(n);
    rx_time_us_ = monotonic_us();
    return true;
  }

  static constexpr int kMaxSkips = 64;    // bounded loop over ignorable frames per receive()
  static constexpr std::size_t kBatch = 32;
  static constexpr int kMaxBatches = 64;  // send_many: at most 64 * 32 frames per call
  std::array<canfd_frame, kBatch> rx_{};
  std::array<std::size_t, kBatch> rx_len_{};
  std::size_t rx_next_ = 0;
  std::size_t rx_count_ = 0;
  uint64_t rx_time_us_ = 0;
  bool rx_fault_ = false;
  int fd_;
  bool fd_mode_;
  uint64_t ignored_ = 0;
  std::array<char, 96> desc_{};
};

Expected<BusHandle, BusError> open_kernel(std::string_view ifname, const BusOptions& opt) {
  char name[IFNAMSIZ] = {};
  std::memcpy(name, ifname.data(), ifname.size());
  const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd < 0) {
    if (errno == EAFNOSUPPORT || errno == EPROTONOSUPPORT) {
      return fail(BusErrorCode::kNoKernelCan,
                  "--bus %s: kernel has no CAN support (socket(AF_CAN): %s); use --bus local:NAME "
                  "or run inside UML (scripts/uml-vcan)", name, std::strerror(errno));
    }
    return fail(BusErrorCode::kSystem, "--bus %s: socket(AF_CAN) failed: %s", name, std::strerror(errno));
  }
  const unsigned index = if_nametoindex(name);
  if (index == 0) {
    ::close(fd);
    return fail(BusErrorCode::kInterfaceMissing,
                "--bus %s: no such CAN interface (create it: ip link add dev %s type vcan && "
                "ip link set %s mtu 72 && ip link set up %s)", name, name, name, name);
  }
  ifreq ifr{};
  std::memcpy(ifr.ifr_name, name, sizeof name);
  bool fd_mode = false;
  if (::ioctl(fd, SIOCGIFMTU, &ifr) == 0 && ifr.ifr_mtu == static_cast<int>(CANFD_MTU)) {
    const int on = 1;
    fd_mode = ::setsockopt(fd, SOL_CAN_RAW, CAN_RAW_FD_FRAMES, &on, sizeof on) == 0;
  }
  if (!fd_mode && opt.require_fd) {
    ::close(fd);
    return fail(BusErrorCode::kNoFd,
                "--bus %s: interface is not CAN FD capable (MTU %d, need 72: ip link set %s mtu 72)",
                name, ifr.ifr_mtu, name);
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = static_cast<int>(index);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    const int err = errno;
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus %s: bind failed: %s", name, std::strerror(err));
  }
  auto* bus = new (std::nothrow) KernelBus(fd, fd_mode, ifname);
  if (bus == nullptr) {
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus %s: out of memory", name);
  }
  bus->load().set_bitrate(opt.bitrate);
  return BusHandle(bus);
}

// ---- local shared-memory bus ---------------------------------------------------------------
// Layout of /dev/shm/canopy-bus-NAME: a header, then `capacity` slots. A writer claims a
// sequence number s (fetch_add on write_seq), marks slot s % capacity as being written
// (seq = (s + 1) | kWriting), copies the frame, then publishes seq = s + 1. A reader with
// cursor c reads the slot when its seq is exactly c + 1 and re-checks it after copying (a
// seqlock), so a frame overwritten mid-copy is never returned. A seq beyond c + 1 means the
// ring lapped the reader: the missed frames are counted as lost and the cursor jumps forward.
constexpr uint64_t kMagic = 0x4E41432D59504E43ULL;   // "CNPY-CAN"
constexpr uint64_t kMagicInitialising = 1;
constexpr uint32_t kLayoutVersion = 1;
constexpr uint64_t kWriting = 1ULL << 63;

struct alignas(64) ShmHeader {
  std::atomic<uint64_t> magic;
  uint32_t version;
  uint32_t capacity;
  uint32_t slot_size;
  uint32_t frame_size;
  std::atomic<uint32_t> next_client;
  alignas(64) std::atomic<uint64_t> write_seq;
  alignas(64) std::atomic<uint32_t> futex_word;
  std::atomic<uint32_t> waiters;
  // CPU of the latest send() (-1 unknown), for separate_from_peer. It sits in what was padding
  // of layout 1 (sizeof unchanged), so builds with and without it share a segment; an older
  // build leaves it 0 and never updates it, which can only mislead the one-time hint.
  std::atomic<int32_t> sender_cpu;
};

struct ShmSlot {
  std::atomic<uint64_t> seq;
  uint32_t sender;
  uint32_t reserved;
  hal::CanFrame frame;
};

static_assert(sizeof(ShmHeader) == 192, "ShmHeader must keep layout 1's size");
static_assert(std::atomic<uint64_t>::is_always_lock_free && std::atomic<uint32_t>::is_always_lock_free,
              "shared-memory ring needs lock-free atomics");
static_assert(std::is_trivially_copyable_v<hal::CanFrame>);
// x86-64 and aarch64 processes share one ring (canopy-sim with canopy-linux under
// qemu-aarch64-static): the same sizes, alignment and offsets on both (LP64, little-endian).
static_assert(sizeof(hal::CanFrame) == 80 && alignof(hal::CanFrame) == 8 &&
                  offsetof(hal::CanFrame, id) == 8 && offsetof(hal::CanFrame, data) == 14,
              "hal::CanFrame's layout is part of the shared-memory bus");
static_assert(sizeof(ShmSlot) == 96 && alignof(ShmSlot) == 8 && alignof(ShmHeader) == 64,
              "ShmSlot's layout is part of the shared-memory bus");

// One spin-wait hint to the CPU (x86 PAUSE, Arm YIELD): polls cost less power and leave the
// sibling hyper-thread and the peer's cache line alone.
inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__) || defined(__arm__)
  asm volatile("yield" ::: "memory");
#endif
}

long futex(std::atomic<uint32_t>* addr, int op, uint32_t val, const timespec* timeout) {
  return ::syscall(SYS_futex, reinterpret_cast<uint32_t*>(addr), op, val, timeout, nullptr, 0);
}

class LocalBus final : public Bus {
 public:
  // fd: the segment's descriptor, holding a shared flock() for as long as this handle lives.
  LocalBus(void* map, std::size_t map_size, int fd, const char* shm_path, std::string_view name, const BusOptions& opt)
      : map_(map), map_size_(map_size), fd_(fd), spin_us_(opt.spin_us), busy_max_us_(opt.busy_spin_us),
        busy_us_(opt.busy_spin_us), separate_(opt.separate_from_peer) {
    std::snprintf(shm_path_.data(), shm_path_.size(), "%s", shm_path);
    hdr_ = static_cast<ShmHeader*>(map);
    slots_ = reinterpret_cast<ShmSlot*>(static_cast<char*>(map) + sizeof(ShmHeader));
    mask_ = hdr_->capacity - 1;
    client_ = hdr_->next_client.fetch_add(1, std::memory_order_relaxed) + 1;
    cursor_ = hdr_->write_seq.load(std::memory_order_acquire);
    std::snprintf(desc_.data(), desc_.size(), "local:%.*s (userspace shared-memory bus, CAN FD)",
                  static_cast<int>(name.size()), name.data());
  }
  // The last handle out removes the segment: no other handle (in any process) holds its shared
  // lock, so the exclusive one is granted. A failed try has dropped the shared lock (flock
  // converts by unlocking first), so of two handles closing at once the later one removes it.
  ~LocalBus() override {
    ::munmap(map_, map_size_);
    if (::flock(fd_, LOCK_EX | LOCK_NB) == 0) ::shm_unlink(shm_path_.data());
    ::close(fd_);
  }
  LocalBus(const LocalBus&) = delete;
  LocalBus& operator=(const LocalBus&) = delete;

  hal::CanStatus send(const hal::CanFrame& f) override {
    if (!frame_length_ok(f) || f.id > CAN_EFF_MASK) return hal::CanStatus::kBadFrame;
    const uint64_t s = hdr_->write_seq.fetch_add(1, std::memory_order_acq_rel);
    ShmSlot& slot = slots_[s & mask_];
    slot.seq.store((s + 1) | kWriting, std::memory_order_relaxed);
    std::atomic_thread_fence(std::memory_order_release);
    slot.sender = client_;
    std::memcpy(static_cast<void*>(&slot.frame), &f, sizeof f);
    slot.seq.store(s + 1, std::memory_order_release);
    if (separate_) hdr_->sender_cpu.store(::sched_getcpu(), std::memory_order_relaxed);   // glibc: rseq read
    hdr_->futex_word.fetch_add(1);          // seq_cst: pairs with the waiter's
    if (hdr_->waiters.load() != 0) {          // waiters++ then futex_word load (Dekker)
      futex(&hdr_->futex_word, FUTEX_WAKE, INT32_MAX, nullptr);
    }
    note_sent(f);
    return hal::CanStatus::kOk;
  }

  hal::CanStatus receive(hal::CanFrame& out) override {
    for (uint32_t guard = 0; guard <= mask_ + 1; ++guard) {
      const uint64_t c = cursor_;
      ShmSlot& slot = slots_[c & mask_];
      const uint64_t v1 = slot.seq.load(std::memory_order_acquire);
      const uint64_t seq = v1 & ~kWriting;
      if (seq < c + 1) return hal::CanStatus::kNoData;   // not written (or not finished) yet
      if (seq > c + 1) {                                 // lapped: skip to the oldest still held
        skip_lapped();
        continue;
      }
      if ((v1 & kWriting) != 0) return hal::CanStatus::kNoData;
      hal::CanFrame copy;
      std::memcpy(&copy, static_cast<const void*>(&slot.frame), sizeof copy);
      const uint32_t sender = slot.sender;
      std::atomic_thread_fence(std::memory_order_acquire);
      if (slot.seq.load(std::memory_order_relaxed) != v1) {   // overwritten while copying
        skip_lapped();
        continue;
      }
      ++cursor_;
      if (sender == client_) continue;                   // our own frame: not echoed back
      out = copy;
      out.timestamp_us = monotonic_us();
      note_received(out, sender < client_);   // clients are numbered in the order they joined
      return hal::CanStatus::kOk;
    }
    return hal::CanStatus::kNoData;
  }

  bool fd_enabled() const override { return true; }

  bool wait_readable(uint32_t timeout_us) override {
    ++stats_.waits;
    if (readable()) {
      ++stats_.ready;
      return true;
    }
    const uint64_t start = monotonic_us();
    const bool ready = poll_then_sleep(start, timeout_us);
    stats_.waited_us += monotonic_us() - start;
    return ready;
  }

  WaitStats wait_stats() const override { return stats_; }

  const char* describe() const override { return desc_.data(); }
  uint64_t lost_frames() const override { return lost_; }
  uint64_t ignored_frames() const override { return 0; }

 private:
  // Three phases, each bounded: busy poll (no syscall; adaptive budget), yielding poll, futex.
  bool poll_then_sleep(uint64_t start, uint32_t timeout_us) {
    const uint64_t deadline = start + timeout_us;
    // 1. Busy poll: a peer running on another core is seen ~0.1 us after it publishes, with no
    //    system call on either side (the sender skips FUTEX_WAKE while nobody sleeps).
    const bool probe = ++waits_since_probe_ >= kBusyProbeEvery;
    if (probe) waits_since_probe_ = 0;
    const uint64_t busy = std::min<uint64_t>(probe ? busy_max_us_ : busy_us_, timeout_us);
    if (busy > 0) {
      const uint64_t busy_end = start + busy;
      bool seen = false;
      for (uint64_t now = start; !seen && now < busy_end; now = monotonic_us()) {   // bounded by busy_end
        for (uint32_t i = 0; i < kPollsPerClockRead && !seen; ++i) {
          seen = readable();
          if (!seen) cpu_relax();
        }
      }
      adapt_busy(seen, probe);
      if (seen) {
        ++stats_.busy_hits;
        return true;
      }
    }
    // 2. Yielding poll: lets a peer that shares this core (or waits for one) run and answer.
    const uint64_t spin_end = std::min(monotonic_us() + spin_us_, deadline);
    while (monotonic_us() < spin_end) {   // bounded by spin_end
      ::sched_yield();
      if (readable()) {
        ++stats_.yield_hits;
        note_yield_hit();
        return true;
      }
    }
    // 3. Sleep on the futex word; a sender bumps it and calls FUTEX_WAKE only while `waiters` > 0.
    ++stats_.sleeps;
    hdr_->waiters.fetch_add(1);
    bool ready = false;
    while (true) {   // bounded by the deadline
      const uint32_t word = hdr_->futex_word.load();
      if (readable()) {
        ready = true;
        break;
      }
      const uint64_t now = monotonic_us();
      if (now >= deadline) break;
      const uint64_t left = deadline - now;
      timespec ts{static_cast<time_t>(left / kUsPerSecond), static_cast<long>((left % kUsPerSecond) * kNsPerUs)};
      futex(&hdr_->futex_word, FUTEX_WAIT, word, &ts);
    }
    hdr_->waiters.fetch_sub(1, std::memory_order_acq_rel);
    if (!ready) ++stats_.timeouts;
    return ready;
  }

  // Busy-poll budget: back to the full budget after a busy poll saw the frame; halved after one
  // that did not (the peer was descheduled or shares this core, so polling only delayed it).
  // Every kBusyProbeEvery-th wait polls for the full budget, so a peer that got a core of its own
  // again is noticed (cost while it has not: one full budget per kBusyProbeEvery waits).
  void adapt_busy(bool seen, bool probe) {
    if (seen) {
      busy_us_ = busy_max_us_;
    } else if (!probe || busy_us_ == busy_max_us_) {
      busy_us_ /= 2;
    }
  }

  // separate_from_peer: a frame that only came once this thread yielded, sent from this very
  // CPU, means the peer and this thread share a core and every hand-over is a context switch.
  // After kSameCpuStreak such waits in a row this thread leaves that CPU (its affinity mask
  // loses it; once per handle, only if another CPU remains), so both can busy-poll on cores of
  // their own. The peer stays free; if the scheduler later puts it on our core it moves itself.
  void note_yield_hit() {
    if (!separate_ || separated_) return;
    const int here = ::sched_getcpu();
    if (here < 0 || hdr_->sender_cpu.load(std::memory_order_relaxed) != here) {
      same_cpu_streak_ = 0;
      return;
    }
    if (++same_cpu_streak_ < kSameCpuStreak) return;
    separated_ = true;
    cpu_set_t mask;
    CPU_ZERO(&mask);
    if (::sched_getaffinity(0, sizeof mask, &mask) != 0 || !CPU_ISSET(here, &mask) || CPU_COUNT(&mask) < 2) return;
    CPU_CLR(here, &mask);
    if (::sched_setaffinity(0, sizeof mask, &mask) == 0) stats_.left_cpu = here;
  }

  // True if the next receive() would return a frame (skipping our own frames).
  bool readable() {
    for (uint32_t guard = 0; guard <= mask_ + 1; ++guard) {
      const uint64_t c = cursor_;
      ShmSlot& slot = slots_[c & mask_];
      const uint64_t v1 = slot.seq.load(std::memory_order_acquire);
      if (v1 == c + 1) {
        if (slot.sender != client_) return true;
        ++cursor_;   // our own frame: consume it here
        continue;
      }
      if ((v1 & ~kWriting) > c + 1) return true;   // lapped: receive() will resync and deliver
      return false;
    }
    return false;
  }

  void skip_lapped() {
    const uint64_t w = hdr_->write_seq.load(std::memory_order_acquire);
    // Leave a margin of a quarter ring so the writers do not lap us again straight away.
    const uint64_t oldest = w > (mask_ + 1) ? w - (mask_ + 1) + ((mask_ + 1) / 4) : 0;
    if (oldest > cursor_) {
      lost_ += oldest - cursor_;
      cursor_ = oldest;
    } else {
      ++lost_;
      ++cursor_;
    }
  }

  void* map_;
  std::size_t map_size_;
  int fd_;
  std::array<char, 96> shm_path_{};
  static constexpr uint32_t kPollsPerClockRead = 8;   // ring polls (+ PAUSE) between clock reads
  static constexpr uint32_t kBusyProbeEvery = 256;    // waits between full-budget busy polls
  uint32_t spin_us_;
  uint32_t busy_max_us_;
  uint32_t busy_us_;
  static constexpr uint32_t kSameCpuStreak = 64;      // yield hits from our own CPU before leaving it
  uint32_t waits_since_probe_ = 0;
  bool separate_;
  bool separated_ = false;
  uint32_t same_cpu_streak_ = 0;
  WaitStats stats_{};
  ShmHeader* hdr_ = nullptr;
  ShmSlot* slots_ = nullptr;
  uint64_t mask_ = 0;
  uint32_t client_ = 0;
  uint64_t cursor_ = 0;
  uint64_t lost_ = 0;
  std::array<char, 128> desc_{};
};

bool valid_local_name(std::string_view n) {
  if (n.empty() || n.size() > kMaxLocalName) return false;
  return std::all_of(n.begin(), n.end(), [](char ch) {
    return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.';
  });
}

bool valid_ifname(std::string_view n) {
  if (n.empty() || n.size() > kMaxIfName) return false;
  return std::all_of(n.begin(), n.end(), [](char ch) {
    return (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
           ch == '_' || ch == '-' || ch == '.';
  });
}

void shm_name(std::string_view name, char (&out)[96]) {
  std::snprintf(out, sizeof out, "%s%.*s", kShmPrefix, static_cast<int>(name.size()), name.data());
}

std::size_t map_bytes(uint32_t capacity) { return sizeof(ShmHeader) + std::size_t{capacity} * sizeof(ShmSlot); }

Expected<BusHandle, BusError> open_local(std::string_view name, const BusOptions& opt) {
  const int n = static_cast<int>(name.size());
  if (!valid_local_name(name)) {
    return fail(BusErrorCode::kBadName,
                "--bus local:%.*s: bad name (1-64 characters of A-Z a-z 0-9 _ . -)", n, name.data());
  }
  uint32_t cap = opt.local_capacity;
  if (cap < kMinCapacity || cap > kMaxCapacity || (cap & (cap - 1)) != 0) {
    return fail(BusErrorCode::kUnknownSpec, "--bus local:%.*s: ring capacity %u is not a power of two in [%u, %u]",
                n, name.data(), cap, kMinCapacity, kMaxCapacity);
  }
  char path[96];
  shm_name(name, path);
  const int fd = ::shm_open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (fd < 0) {
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: shm_open(%s) failed: %s", n, name.data(), path,
                std::strerror(errno));
  }
  // A shared lock for the handle's lifetime: the last handle to close removes the segment.
  if (::flock(fd, LOCK_SH) != 0) {
    const int err = errno;
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: flock failed: %s", n, name.data(), std::strerror(err));
  }
  struct stat st{};
  if (::fstat(fd, &st) != 0) {
    const int err = errno;
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: fstat failed: %s", n, name.data(), std::strerror(err));
  }
  if (st.st_size == 0) {
    if (::ftruncate(fd, static_cast<off_t>(map_bytes(cap))) != 0) {
      const int err = errno;
      ::close(fd);
      return fail(BusErrorCode::kSystem, "--bus local:%.*s: ftruncate failed: %s", n, name.data(), std::strerror(err));
    }
  } else if (static_cast<std::size_t>(st.st_size) < sizeof(ShmHeader)) {
    ::close(fd);
    return fail(BusErrorCode::kShmIncompatible,
                "--bus local:%.*s: /dev/shm%s is too small to be a Canopy bus (remove it)", n, name.data(), path);
  }
  // Map the header first to learn the capacity of an existing ring.
  void* hmap = ::mmap(nullptr, sizeof(ShmHeader), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (hmap == MAP_FAILED) {
    const int err = errno;
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: mmap failed: %s", n, name.data(), std::strerror(err));
  }
  auto* hdr = static_cast<ShmHeader*>(hmap);
  uint64_t expected = 0;
  if (hdr->magic.compare_exchange_strong(expected, kMagicInitialising)) {
    hdr->version = kLayoutVersion;
    hdr->capacity = cap;
    hdr->slot_size = sizeof(ShmSlot);
    hdr->frame_size = sizeof(hal::CanFrame);
    hdr->sender_cpu.store(-1, std::memory_order_relaxed);
    hdr->magic.store(kMagic, std::memory_order_release);
  } else {
    for (int i = 0; i < kInitWaitMs && hdr->magic.load(std::memory_order_acquire) == kMagicInitialising; ++i) {
      ::usleep(1000);
    }
  }
  const bool ok = hdr->magic.load(std::memory_order_acquire) == kMagic && hdr->version == kLayoutVersion &&
                  hdr->slot_size == sizeof(ShmSlot) && hdr->frame_size == sizeof(hal::CanFrame) &&
                  hdr->capacity >= kMinCapacity && hdr->capacity <= kMaxCapacity &&
                  (hdr->capacity & (hdr->capacity - 1)) == 0;
  cap = hdr->capacity;
  ::munmap(hmap, sizeof(ShmHeader));
  if (!ok) {
    ::close(fd);
    return fail(BusErrorCode::kShmIncompatible,
                "--bus local:%.*s: /dev/shm%s has another layout or version (stop its users and remove it)", n,
                name.data(), path);
  }
  if (::fstat(fd, &st) != 0 || static_cast<std::size_t>(st.st_size) < map_bytes(cap)) {
    ::close(fd);
    return fail(BusErrorCode::kShmIncompatible, "--bus local:%.*s: /dev/shm%s is truncated (remove it)", n,
                name.data(), path);
  }
  void* map = ::mmap(nullptr, map_bytes(cap), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  if (map == MAP_FAILED) {
    const int err = errno;
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: mmap failed: %s", n, name.data(), std::strerror(err));
  }
  auto* bus = new (std::nothrow) LocalBus(map, map_bytes(cap), fd, path, name, opt);
  if (bus == nullptr) {
    ::munmap(map, map_bytes(cap));
    ::close(fd);
    return fail(BusErrorCode::kSystem, "--bus local:%.*s: out of memory", n, name.data());
  }
  bus->load().set_bitrate(opt.bitrate);
  return BusHandle(bus);
}

}  // namespace

// ---- bus load ------------------------------------------------------------------------------
uint32_t frame_wire_bits(const hal::CanFrame& f) {
  if (!f.fd) return classic_bits(f.len);
  const FdBits b = fd_bits(f.len);
  return b.nominal + b.data;
}

uint64_t frame_wire_ns(const hal::CanFrame& f, const Bitrate& rate) {
  if (!f.fd) return uint64_t{classic_bits(f.len)} * kNsPerSecond / rate.nominal_bps;
  const FdBits b = fd_bits(f.len);
  return uint64_t{b.nominal} * kNsPerSecond / rate.nominal_bps + uint64_t{b.data} * kNsPerSecond / rate.data_bps;
}

void BusLoad::record(const hal::CanFrame& f) {
  const uint16_t dtid = static_cast<uint16_t>((f.id >> kDtidShift) & kDtidMask);
  Entry* e = nullptr;
  for (std::size_t i = 0; i < used_; ++i) {
    if (entries_[i].data_type_id == dtid) {
      e = &entries_[i];
      break;
    }
  }
  if (e == nullptr) {
    if (used_ < kMaxTypes) {
      e = &entries_[used_++];
      e->data_type_id = dtid;
    } else {
      e = &other_;
    }
  }
  ++e->frames;
  e->bytes += f.len;
  e->wire_ns += frame_wire_ns(f, rate_);
}

void BusLoad::reset() {
  entries_ = {};
  used_ = 0;
  other_ = Entry{};
}

uint64_t BusLoad::total_wire_ns() const {
  uint64_t sum = other_.wire_ns;
  for (std::size_t i = 0; i < used_; ++i) sum += entries_[i].wire_ns;
  return sum;
}

double BusLoad::load(uint64_t window_us) const {
  if (window_us == 0) return 0.0;
  return static_cast<double>(total_wire_ns()) / (static_cast<double>(window_us) * kNsPerUs);
}

std::size_t BusLoad::format(uint64_t window_us, std::span<char> out) const {
  if (out.empty()) return 0;
  std::size_t pos = 0;
  auto put = [&](const char* fmt, auto... args) {
    if (pos + 1 >= out.size()) return;
    const int n = std::snprintf(out.data() + pos, out.size() - pos, fmt, args...);
    if (n > 0) pos = std::min(out.size() - 1, pos + static_cast<std::size_t>(n));
  };
  const double secs = static_cast<double>(window_us) / static_cast<double>(kUsPerSecond);
  const double window_ns = static_cast<double>(window_us) * kNsPerUs;
  put("bus load over %.3f s at %u/%u bit/s (worst-case stuffing)\n", secs, rate_.nominal_bps, rate_.data_bps);
  auto line = [&](const Entry& e, const char* name) {
    put("  %5u %-45s %9.1f fr/s %6.2f %%\n", static_cast<unsigned>(e.data_type_id), name,
        secs > 0 ? static_cast<double>(e.frames) / secs : 0.0,
        window_ns > 0 ? 100.0 * static_cast<double>(e.wire_ns) / window_ns : 0.0);
  };
  for (std::size_t i = 0; i < used_; ++i) {
    const dronecan::TypeInfo* t = dronecan::find_known_type(entries_[i].data_type_id);
    line(entries_[i], t != nullptr ? t->name : "(unknown type)");
  }
  if (other_.frames != 0) line(other_, "(other types)");
  put("  total %6.2f %%\n", 100.0 * load(window_us));
  return pos;
}

// ---- factory -------------------------------------------------------------------------------
Expected<BusHandle, BusError> open_bus(std::string_view spec, const BusOptions& options) {
  if (spec.substr(0, kLocalPrefix.size()) == kLocalPrefix) {
    return open_local(spec.substr(kLocalPrefix.size()), options);
  }
  if (!valid_ifname(spec)) {
    return fail(BusErrorCode::kUnknownSpec,
                "unknown bus '%.*s': expected a SocketCAN interface (vcan0, can0) or local:NAME",
                static_cast<int>(std::min<std::size_t>(spec.size(), 80)), spec.data());
  }
  return open_kernel(spec, options);
}

bool unlink_local_bus(std::string_view name) {
  if (!valid_local_name(name)) return false;
  char path[96];
  shm_name(name, path);
  return ::shm_unlink(path) == 0;
}

std::size_t local_bus_path(std::string_view name, std::span<char> out) {
  if (out.empty()) return 0;
  const int n = std::snprintf(out.data(), out.size(), "/dev/shm%s%.*s", kShmPrefix,
                              static_cast<int>(name.size()), name.data());
  return n < 0 ? 0 : std::min(out.size() - 1, static_cast<std::size_t>(n));
}

}  // namespace canopy::socketcan
