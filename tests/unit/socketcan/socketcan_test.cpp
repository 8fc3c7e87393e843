// Bus driver tests: spec parsing and error messages, the userspace shared-memory bus (threads and
// processes), lost-frame detection, blocking wait, and bus-load arithmetic. The kernel SocketCAN
// path is exercised for real by tests/bus inside User-Mode Linux.
#include "drivers/socketcan/socketcan.hpp"

#include <gtest/gtest.h>
#include <sched.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "firmware/dronecan/dronecan.hpp"

namespace sc = canopy::socketcan;
using canopy::hal::CanFrame;
using canopy::hal::CanStatus;

namespace {

// A bus name unique to this process and test, removed again at the end.
class LocalName {
 public:
  explicit LocalName(const char* tag) {
    name_ = std::string("t") + std::to_string(::getpid()) + "-" + tag;
    sc::unlink_local_bus(name_);
  }
  ~LocalName() { sc::unlink_local_bus(name_); }
  std::string spec() const { return "local:" + name_; }
  const std::string& name() const { return name_; }

 private:
  std::string name_;
};

sc::BusHandle open_or_die(const std::string& spec, const sc::BusOptions& o = {}) {
  auto r = sc::open_bus(spec, o);
  EXPECT_TRUE(r.has_value()) << (r ? "" : r.error().what());
  return r ? *r : nullptr;
}

CanFrame make_frame(uint32_t id, uint8_t len, bool fd, uint8_t fill) {
  CanFrame f;
  f.id = id;
  f.len = len;
  f.fd = fd;
  for (std::size_t i = 0; i < len; ++i) f.data[i] = static_cast<uint8_t>(fill + i);
  return f;
}

}  // namespace

TEST(SocketcanSpec, UnknownSpecsAreRefusedByName) {
  for (const char* bad : {"", "tcp:1234", "vcan 0", "an-interface-name-too-long", "a/b"}) {
    auto r = sc::open_bus(bad);
    ASSERT_FALSE(r.has_value()) << bad;
    EXPECT_EQ(r.error().code, sc::BusErrorCode::kUnknownSpec) << bad;
    EXPECT_NE(std::string(r.error().what()).find("local:NAME"), std::string::npos);
  }
}

TEST(SocketcanSpec, BadLocalNamesAreRefused) {
  for (const char* bad : {"local:", "local:a/b", "local:sp ace", "local:../etc"}) {
    auto r = sc::open_bus(bad);
    ASSERT_FALSE(r.has_value()) << bad;
    EXPECT_EQ(r.error().code, sc::BusErrorCode::kBadName) << bad;
  }
}

TEST(SocketcanSpec, KernelBusErrorNamesTheProblem) {
  auto r = sc::open_bus("vcan0");
  if (r.has_value()) GTEST_SKIP() << "vcan0 exists here (kernel CAN available); error path not reachable";
  const std::string msg = r.error().what();
  switch (r.error().code) {
    case sc::BusErrorCode::kNoKernelCan:
      EXPECT_NE(msg.find("kernel has no CAN support"), std::string::npos) << msg;
      EXPECT_NE(msg.find("scripts/uml-vcan"), std::string::npos) << msg;
      EXPECT_NE(msg.find("local:NAME"), std::string::npos) << msg;
      break;
    case sc::BusErrorCode::kInterfaceMissing:
      EXPECT_NE(msg.find("ip link add dev vcan0 type vcan"), std::string::npos) << msg;
      break;
    default:
      ADD_FAILURE() << "unexpected error: " << msg;
  }
  auto missing = sc::open_bus("nosuchcan7");
  ASSERT_FALSE(missing.has_value());
  EXPECT_NE(std::string(missing.error().what()).find("nosuchcan7"), std::string::npos);
}

TEST(SocketcanLocal, DeliversToOtherHandlesButNotBackToSender) {
  LocalName n("deliver");
  auto a = open_or_die(n.spec());
  auto b = open_or_die(n.spec());
  ASSERT_TRUE(a && b);
  EXPECT_TRUE(a->fd_enabled());
  EXPECT_NE(std::string(a->describe()).find("local:" + n.name()), std::string::npos);
  const CanFrame f = make_frame(canopy::dronecan::make_message_id(8, 1003, 10), 64, true, 3);
  ASSERT_EQ(a->send(f), CanStatus::kOk);
  CanFrame got;
  ASSERT_EQ(b->receive(got), CanStatus::kOk);
  EXPECT_EQ(got.id, f.id);
  EXPECT_EQ(got.len, 64);
  EXPECT_TRUE(got.fd);
  EXPECT_EQ(got.data, f.data);
  EXPECT_GT(got.timestamp_us, 0u);
  EXPECT_EQ(b->receive(got), CanStatus::kNoData);
  EXPECT_EQ(a->receive(got), CanStatus::kNoData);  // no echo of own frames
}

// Two processes claiming one DroneCAN node ID: the handle that joined later and has sent from
// node 10 names it when a frame from node 10 arrives; the earlier one only counts the
// newcomer's frames (it is not the one to give up). Other nodes and anonymous frames never count.
TEST(SocketcanLocal, ANewcomerSendingFromAnOwnedNodeIdIsTheDuplicate) {
  LocalName n("dup");
  auto first = open_or_die(n.spec());
  auto later = open_or_die(n.spec());
  namespace dc = canopy::dronecan;
  ASSERT_EQ(first->send(make_frame(dc::make_message_id(8, 341, 10), 8, false, 0)), CanStatus::kOk);
  ASSERT_EQ(later->send(make_frame(dc::make_message_id(8, 341, 11), 8, false, 0)), CanStatus::kOk);
  ASSERT_EQ(later->send(make_frame(dc::make_message_id(8, 341, 0), 8, false, 0)), CanStatus::kOk);
  CanFrame f;
  while (first->receive(f) == CanStatus::kOk) {
  }
  EXPECT_EQ(first->frames_from_own_nodes(), 0u) << "node 11 and an anonymous frame are not ours";
  ASSERT_EQ(later->send(make_frame(dc::make_message_id(8, 1030, 10), 8, false, 0)), CanStatus::kOk);
  while (first->receive(f) == CanStatus::kOk) {
  }
  EXPECT_EQ(first->frames_from_own_nodes(), 1u);
  EXPECT_EQ(first->duplicate_node(), 0) << "the first user of node 10 flies on";
  while (later->receive(f) == CanStatus::kOk) {
  }
  EXPECT_EQ(later->duplicate_node(), 10) << "the newcomer gives node 10 up";
}

TEST(SocketcanLocal, EveryReaderGetsEveryFrameInOrder) {
  LocalName n("readers");
  auto tx = open_or_die(n.spec());
  sc::BusHandle rx[3] = {open_or_die(n.spec()), open_or_die(n.spec()), open_or_die(n.spec())};
  for (uint8_t i = 0; i < 100; ++i) ASSERT_EQ(tx->send(make_frame(i, 8, false, i)), CanStatus::kOk);
  for (auto& r : rx) {
    for (uint32_t i = 0; i < 100; ++i) {
      CanFrame f;
      ASSERT_EQ(r->receive(f), CanStatus::kOk);
      ASSERT_EQ(f.id, i);
      ASSERT_FALSE(f.fd);
    }
    CanFrame f;
    EXPECT_EQ(r->receive(f), CanStatus::kNoData);
    EXPECT_EQ(r->lost_frames(), 0u);
  }
}

TEST(SocketcanLocal, ReaderThatFallsBehindCountsLostFrames) {
  LocalName n("lost");
  sc::BusOptions o;
  o.local_capacity = 64;
  auto tx = open_or_die(n.spec(), o);
  auto rx = open_or_die(n.spec(), o);
  for (uint32_t i = 0; i < 200; ++i) ASSERT_EQ(tx->send(make_frame(i, 1, false, 0)), CanStatus::kOk);
  CanFrame f;
  uint32_t received = 0;
  uint32_t first = 0;
  while (rx->receive(f) == CanStatus::kOk) {
    if (received == 0) first = f.id;
    ++received;
  }
  EXPECT_GT(rx->lost_frames(), 0u);
  EXPECT_EQ(rx->lost_frames() + received, 200u);   // nothing silently vanishes
  EXPECT_EQ(first, rx->lost_frames());             // resumed right after the lost ones
  EXPECT_LE(received, 64u);
}

TEST(SocketcanLocal, SendRefusesInvalidLengths) {
  LocalName n("badlen");
  auto bus = open_or_die(n.spec());
  EXPECT_EQ(bus->send(make_frame(1, 9, false, 0)), CanStatus::kBadFrame);
  EXPECT_EQ(bus->send(make_frame(1, 13, true, 0)), CanStatus::kBadFrame);
  EXPECT_EQ(bus->send(make_frame(1u << 29, 1, false, 0)), CanStatus::kBadFrame);
  EXPECT_EQ(bus->send(make_frame(1, 12, true, 0)), CanStatus::kOk);
}

TEST(SocketcanLocal, WaitReadableTimesOutWhenIdle) {
  LocalName n("idle");
  auto bus = open_or_die(n.spec());
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(bus->wait_readable(20'000));
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(us, 19'000);
  EXPECT_LT(us, 1'000'000);
}

TEST(SocketcanLocal, WaitReadableWakesWhenAnotherThreadSends) {
  LocalName n("wake");
  sc::BusOptions o;
  o.busy_spin_us = 0;  // go straight to the futex
  o.spin_us = 0;
  auto rx = open_or_die(n.spec(), o);
  auto tx = open_or_die(n.spec(), o);
  std::thread sender([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    tx->send(make_frame(42, 2, false, 0));
  });
  const auto t0 = std::chrono::steady_clock::now();
  const bool ready = rx->wait_readable(5'000'000);
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0).count();
  sender.join();
  ASSERT_TRUE(ready);
  EXPECT_LT(ms, 2000);
  const sc::WaitStats st = rx->wait_stats();
  EXPECT_EQ(st.waits, 1u);
  EXPECT_EQ(st.busy_hits + st.yield_hits, 0u);   // both polling phases were switched off
  EXPECT_EQ(st.sleeps + st.ready, 1u);           // slept (or the frame beat us to it)
  CanFrame f;
  ASSERT_EQ(rx->receive(f), CanStatus::kOk);
  EXPECT_EQ(f.id, 42u);
}

TEST(SocketcanLocal, WorksAcrossProcesses) {
  LocalName n("procs");
  auto rx = open_or_die(n.spec());
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    auto r = sc::open_bus(n.spec());
    if (!r) ::_exit(2);
    for (uint32_t i = 0; i < 500; ++i) {
      if ((*r)->send(make_frame(i, 64, true, static_cast<uint8_t>(i))) != CanStatus::kOk) ::_exit(3);
    }
    ::_exit(0);
  }
  uint32_t next = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (next < 500 && std::chrono::steady_clock::now() < deadline) {
    if (!rx->wait_readable(100'000)) continue;
    CanFrame f;
    while (rx->receive(f) == CanStatus::kOk) {
      ASSERT_EQ(f.id, next);
      ASSERT_EQ(f.data[1], static_cast<uint8_t>(next + 1));
      ++next;
    }
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_EQ(next, 500u);
  EXPECT_EQ(rx->lost_frames(), 0u);
}

namespace {
bool segment_exists(const std::string& name) {
  char path[128];
  sc::local_bus_path(name, path);
  struct stat st{};
  return ::stat(path, &st) == 0;
}
}  // namespace

TEST(SocketcanLocal, TheLastHandleToCloseRemovesTheSegment) {
  LocalName n("last");
  auto a = open_or_die(n.spec());
  auto b = open_or_die(n.spec());
  ASSERT_TRUE(segment_exists(n.name()));
  a.reset();
  EXPECT_TRUE(segment_exists(n.name())) << "removed while another handle was open";
  EXPECT_EQ(b->send(make_frame(1, 8, false, 0)), CanStatus::kOk);
  b.reset();
  EXPECT_FALSE(segment_exists(n.name())) << "the last handle left the segment in /dev/shm";
}

TEST(SocketcanLocal, AProcessThatLeavesFirstKeepsTheSegmentForItsPeer) {
  LocalName n("peer");
  auto mine = open_or_die(n.spec());
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    {
      auto r = sc::open_bus(n.spec());
      if (!r || (*r)->send(make_frame(7, 8, false, 1)) != CanStatus::kOk) ::_exit(2);
    }   // the child's handle closes here, the parent's is still open
    ::_exit(segment_exists(n.name()) ? 0 : 3);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "child status " << status;
  EXPECT_TRUE(segment_exists(n.name()));
  CanFrame f;
  ASSERT_TRUE(mine->wait_readable(1'000'000));
  EXPECT_EQ(mine->receive(f), CanStatus::kOk);
  EXPECT_EQ(f.id, 7u);
  mine.reset();
  EXPECT_FALSE(segment_exists(n.name()));
}

TEST(SocketcanLocal, ForeignSegmentIsRefused) {
  LocalName n("foreign");
  char path[128];
  sc::local_bus_path(n.name(), path);
  FILE* f = std::fopen(path, "wb");
  ASSERT_NE(f, nullptr) << path;
  const char junk[4096] = "this is not a canopy bus";
  std::fwrite(junk, 1, sizeof junk, f);
  std::fclose(f);
  auto r = sc::open_bus(n.spec());
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error().code, sc::BusErrorCode::kShmIncompatible);
  EXPECT_NE(std::string(r.error().what()).find("remove it"), std::string::npos);
}

TEST(SocketcanLocal, BadCapacityIsRefused) {
  LocalName n("cap");
  sc::BusOptions o;
  o.local_capacity = 100;
  auto r = sc::open_bus(n.spec(), o);
  ASSERT_FALSE(r.has_value());
  EXPECT_NE(std::string(r.error().what()).find("power of two"), std::string::npos);
}

TEST(SocketcanLoad, ClassicFrameTimeMatchesWorstCaseFormula) {
  // Extended classic frame, 8 data bytes: 64 + 67 + floor((54 + 64 - 1) / 4) = 160 bits.
  const CanFrame f = make_frame(0, 8, false, 0);
  EXPECT_EQ(sc::frame_wire_bits(f), 160u);
  EXPECT_EQ(sc::frame_wire_ns(f, sc::Bitrate{1'000'000, 5'000'000}), 160'000u);
  EXPECT_EQ(sc::frame_wire_ns(f, sc::Bitrate{500'000, 2'000'000}), 320'000u);
  EXPECT_EQ(sc::frame_wire_bits(make_frame(0, 0, false, 0)), 67u + 13u);
}

TEST(SocketcanLoad, FdDataPhaseRunsAtTheDataRate) {
  const CanFrame fd = make_frame(0, 64, true, 0);
  const uint64_t fast = sc::frame_wire_ns(fd, sc::Bitrate{1'000'000, 5'000'000});
  const uint64_t slow = sc::frame_wire_ns(fd, sc::Bitrate{1'000'000, 1'000'000});
  EXPECT_LT(fast, slow);
  EXPECT_EQ(slow, uint64_t{sc::frame_wire_bits(fd)} * 1000u);
  // One 64-byte FD frame at 5 Mbit/s beats the 7 classic frames RawIMU needs at 1 Mbit/s.
  EXPECT_LT(fast, 7 * sc::frame_wire_ns(make_frame(0, 8, false, 0), sc::Bitrate{}));
}

TEST(SocketcanLoad, AccountsPerDataTypeAndFormatsNames) {
  sc::BusLoad load;
  load.set_bitrate(sc::Bitrate{1'000'000, 5'000'000});
  const CanFrame imu = make_frame(canopy::dronecan::make_message_id(8, 1003, 10), 64, true, 0);
  const CanFrame esc = make_frame(canopy::dronecan::make_message_id(8, 1030, 1), 12, true, 0);
  for (int i = 0; i < 1000; ++i) {
    load.record(imu);
    load.record(esc);
  }
  ASSERT_EQ(load.entries().size(), 2u);
  EXPECT_EQ(load.entries()[0].data_type_id, 1003);
  EXPECT_EQ(load.entries()[0].frames, 1000u);
  EXPECT_EQ(load.entries()[1].bytes, 12000u);
  const double expect = static_cast<double>(1000 * (sc::frame_wire_ns(imu, load.bitrate()) +
                                                    sc::frame_wire_ns(esc, load.bitrate()))) / 1e9;
  EXPECT_NEAR(load.load(1'000'000), expect, 1e-9);
  char buf[1024];
  const std::size_t n = load.format(1'000'000, buf);
  const std::string s(buf, n);
  EXPECT_NE(s.find("uavcan.equipment.ahrs.RawIMU"), std::string::npos) << s;
  EXPECT_NE(s.find("uavcan.equipment.esc.RawCommand"), std::string::npos) << s;
  EXPECT_NE(s.find("total"), std::string::npos) << s;
}

TEST(SocketcanLoad, LocalBusRecordsBothDirections) {
  LocalName n("load");
  auto a = open_or_die(n.spec());
  auto b = open_or_die(n.spec());
  const CanFrame f = make_frame(canopy::dronecan::make_message_id(8, 341, 10), 8, false, 0);
  for (int i = 0; i < 10; ++i) a->send(f);
  CanFrame g;
  while (b->receive(g) == CanStatus::kOk) {
  }
  ASSERT_EQ(a->load().entries().size(), 1u);
  EXPECT_EQ(a->load().entries()[0].frames, 10u);
  ASSERT_EQ(b->load().entries().size(), 1u);
  EXPECT_EQ(b->load().entries()[0].data_type_id, 341);
  EXPECT_EQ(b->load().entries()[0].frames, 10u);
}

// ---- kernel SocketCAN (run inside UML: ctest socketcan_kernel_uml) -------------------------
namespace {
sc::BusHandle open_vcan_or_skip() {
  auto r = sc::open_bus("vcan0");
  return r ? *r : nullptr;
}
constexpr const char* kNoVcan = "no vcan0 here (kernel CAN); this runs inside scripts/uml-vcan (ctest socketcan_kernel_uml)";
}  // namespace

TEST(SocketcanKernel, FdAndClassicFramesCrossBetweenSockets) {
  auto a = open_vcan_or_skip();
  if (!a) GTEST_SKIP() << kNoVcan;
  auto b = open_vcan_or_skip();
  ASSERT_TRUE(b);
  EXPECT_TRUE(a->fd_enabled());
  EXPECT_NE(std::string(a->describe()).find("vcan0 (kernel, CAN FD)"), std::string::npos);
  const CanFrame fd = make_frame(canopy::dronecan::make_message_id(8, 1003, 10), 64, true, 9);
  const CanFrame classic = make_frame(canopy::dronecan::make_message_id(8, 1034, 20), 8, false, 1);
  ASSERT_EQ(a->send(fd), CanStatus::kOk);
  ASSERT_EQ(a->send(classic), CanStatus::kOk);
  ASSERT_TRUE(b->wait_readable(1'000'000));
  CanFrame got;
  ASSERT_EQ(b->receive(got), CanStatus::kOk);
  EXPECT_EQ(got.id, fd.id);
  EXPECT_TRUE(got.fd);
  EXPECT_EQ(got.len, 64);
  EXPECT_EQ(got.data, fd.data);
  ASSERT_EQ(b->receive(got), CanStatus::kOk);
  EXPECT_EQ(got.id, classic.id);
  EXPECT_FALSE(got.fd);
  EXPECT_EQ(got.len, 8);
  EXPECT_EQ(b->receive(got), CanStatus::kNoData);
  EXPECT_EQ(a->receive(got), CanStatus::kNoData);  // own frames are not echoed
  ASSERT_EQ(b->load().entries().size(), 2u);
}

TEST(SocketcanKernel, SendManyKeepsOrderAndReceiveDrainsBursts) {
  auto a = open_vcan_or_skip();
  if (!a) GTEST_SKIP() << kNoVcan;
  auto b = open_vcan_or_skip();
  ASSERT_TRUE(b);
  std::vector<CanFrame> frames;
  for (uint32_t i = 0; i < 100; ++i) frames.push_back(make_frame(i, (i % 2) ? 8 : 12, (i % 2) == 0, static_cast<uint8_t>(i)));
  EXPECT_EQ(a->send_many(frames), 100u);
  uint32_t next = 0;
  for (int guard = 0; guard < 100 && next < 100; ++guard) {
    if (!b->wait_readable(1'000'000)) break;
    CanFrame f;
    while (b->receive(f) == CanStatus::kOk) {
      ASSERT_EQ(f.id, next);
      ASSERT_EQ(f.fd, next % 2 == 0);
      ++next;
    }
  }
  EXPECT_EQ(next, 100u);
}

TEST(SocketcanKernel, InvalidFramesAreRefusedAndIdleWaitTimesOut) {
  auto a = open_vcan_or_skip();
  if (!a) GTEST_SKIP() << kNoVcan;
  EXPECT_EQ(a->send(make_frame(1, 9, false, 0)), CanStatus::kBadFrame);
  EXPECT_EQ(a->send(make_frame(1, 13, true, 0)), CanStatus::kBadFrame);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(a->wait_readable(50'000));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(45));
}

TEST(SocketcanKernel, ClassicOnlyInterfaceIsRefusedWhenFdIsRequired) {
  if (!open_vcan_or_skip()) GTEST_SKIP() << kNoVcan;
  if (std::system("ip link add dev vcan9 type vcan 2>/dev/null && ip link set vcan9 mtu 16 && ip link set up vcan9") != 0) {
    GTEST_SKIP() << "cannot create vcan9 (needs root and the vcan module)";
  }
  auto r = sc::open_bus("vcan9");  // MTU 16 (vcan defaults to 72): classic only
  ASSERT_FALSE(r.has_value());
  EXPECT_EQ(r.error().code, sc::BusErrorCode::kNoFd);
  EXPECT_NE(std::string(r.error().what()).find("mtu 72"), std::string::npos);
  sc::BusOptions o;
  o.require_fd = false;
  auto classic = sc::open_bus("vcan9", o);
  ASSERT_TRUE(classic.has_value());
  EXPECT_FALSE((*classic)->fd_enabled());
  EXPECT_EQ((*classic)->send(make_frame(1, 12, true, 0)), CanStatus::kBadFrame);
  EXPECT_EQ((*classic)->send(make_frame(1, 8, false, 0)), CanStatus::kOk);
  (void)std::system("ip link del dev vcan9");
}

TEST(SocketcanLocal, ReceiveWaitReturnsAFrameOrTimesOut) {
  LocalName n("rxwait");
  auto rx = open_or_die(n.spec());
  auto tx = open_or_die(n.spec());
  CanFrame f;
  EXPECT_EQ(rx->receive_wait(f, 5'000), CanStatus::kNoData);
  std::thread sender([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    tx->send(make_frame(77, 3, false, 0));
  });
  EXPECT_EQ(rx->receive_wait(f, 5'000'000), CanStatus::kOk);
  sender.join();
  EXPECT_EQ(f.id, 77u);
  EXPECT_EQ(f.len, 3);
}

TEST(SocketcanLocal, BusyPollSeesAFrameFromAnotherThreadWithoutSleeping) {
  LocalName n("busy");
  sc::BusOptions o;
  o.busy_spin_us = 3'000'000;   // longer than the sender's delay even on a loaded machine
  auto rx = open_or_die(n.spec(), o);
  auto tx = open_or_die(n.spec(), o);
  std::thread sender([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    tx->send(make_frame(43, 2, false, 0));
  });
  const bool ready = rx->wait_readable(10'000'000);
  sender.join();
  ASSERT_TRUE(ready);
  const sc::WaitStats st = rx->wait_stats();
  EXPECT_EQ(st.sleeps, 0u);
  EXPECT_EQ(st.busy_hits + st.ready, 1u);
  CanFrame f;
  ASSERT_EQ(rx->receive(f), CanStatus::kOk);
  EXPECT_EQ(f.id, 43u);
}

TEST(SocketcanLocal, IdleWaitsStopBusyPollingAfterMisses) {
  LocalName n("adapt");
  sc::BusOptions o;
  o.busy_spin_us = 2'000;   // each miss halves the next wait's busy budget
  o.spin_us = 0;
  auto rx = open_or_die(n.spec(), o);
  constexpr int kWaits = 20;
  timespec c0{}, c1{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c0);
  for (int i = 0; i < kWaits; ++i) EXPECT_FALSE(rx->wait_readable(3'000));
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &c1);
  const double cpu_us = static_cast<double>(c1.tv_sec - c0.tv_sec) * 1e6 + static_cast<double>(c1.tv_nsec - c0.tv_nsec) * 1e-3;
  // Without adaptation 20 waits would busy-poll 40 ms; halving gives ~4 ms in all.
  EXPECT_LT(cpu_us, 15'000.0);
  const sc::WaitStats st = rx->wait_stats();
  EXPECT_EQ(st.waits, static_cast<uint64_t>(kWaits));
  EXPECT_EQ(st.timeouts, static_cast<uint64_t>(kWaits));
  EXPECT_EQ(st.busy_hits, 0u);
}

// Ping-pong between this thread (rx side, allowed on two CPUs but started on the first) and a
// sender thread pinned to that first CPU: hand-overs come after a yield from the same CPU.
struct PingPongResult {
  sc::WaitStats stats;
  bool still_allowed_on_shared_cpu = true;
  int shared_cpu = -1;
};
PingPongResult ping_pong_sharing_a_cpu(const std::string& spec, bool separate) {
  PingPongResult r;
  cpu_set_t all;
  CPU_ZERO(&all);
  if (::sched_getaffinity(0, sizeof all, &all) != 0) return r;
  int cpus[2] = {-1, -1};
  for (int c = 0, k = 0; c < CPU_SETSIZE && k < 2; ++c) {
    if (CPU_ISSET(c, &all)) cpus[k++] = c;
  }
  if (cpus[1] < 0) return r;
  r.shared_cpu = cpus[0];
  cpu_set_t one, two;
  CPU_ZERO(&one);
  CPU_SET(cpus[0], &one);
  two = one;
  CPU_SET(cpus[1], &two);
  sc::BusOptions o;
  o.busy_spin_us = 0;   // every hand-over goes through the yield phase
  // ... and stays in it: a sleep means the peer did not answer for a whole second. (100 ms let
  // one sleep through under qemu-user on a loaded 2-core machine, in CI's aarch64 board tests.)
  o.spin_us = 1'000'000;
  o.separate_from_peer = separate;
  auto a = open_or_die(spec, o);
  auto b = open_or_die(spec, o);
  constexpr int kRounds = 400;
  std::thread echo([&] {
    ::sched_setaffinity(0, sizeof one, &one);
    CanFrame f;
    for (int i = 0; i < kRounds; ++i) {
      if (b->receive_wait(f, 2'000'000) != CanStatus::kOk) return;
      b->send(f);
    }
  });
  ::sched_setaffinity(0, sizeof one, &one);   // start on the shared CPU ...
  ::sched_setaffinity(0, sizeof two, &two);   // ... but free to go
  CanFrame f;
  for (int i = 0; i < kRounds; ++i) {
    a->send(make_frame(static_cast<uint32_t>(i + 1), 8, true, 0));
    if (a->receive_wait(f, 2'000'000) != CanStatus::kOk) break;
  }
  echo.join();
  cpu_set_t now;
  CPU_ZERO(&now);
  ::sched_getaffinity(0, sizeof now, &now);
  r.still_allowed_on_shared_cpu = CPU_ISSET(cpus[0], &now);
  r.stats = a->wait_stats();
  ::sched_setaffinity(0, sizeof all, &all);
  return r;
}

TEST(SocketcanLocal, WaiterLeavesACpuItSharesWithItsPeerOnlyWhenAsked) {
  LocalName n1("sep-off");
  const PingPongResult off = ping_pong_sharing_a_cpu(n1.spec(), false);
  if (off.shared_cpu < 0) GTEST_SKIP() << "needs two CPUs in this process's affinity mask";
  EXPECT_EQ(off.stats.left_cpu, -1);
  EXPECT_TRUE(off.still_allowed_on_shared_cpu);

  LocalName n2("sep-on");
  const PingPongResult on = ping_pong_sharing_a_cpu(n2.spec(), true);
  // The scheduler may move us off the shared CPU by itself first (then there is nothing to do);
  // if the bus moved us, it left exactly the CPU the peer sends from, and only that one.
  if (on.stats.left_cpu != -1) {
    EXPECT_EQ(on.stats.left_cpu, on.shared_cpu);
    EXPECT_FALSE(on.still_allowed_on_shared_cpu);
  } else {
    EXPECT_TRUE(on.still_allowed_on_shared_cpu);
  }
  EXPECT_EQ(on.stats.sleeps, 0u);
}
