// DroneCanNode over an in-memory CanBus: sensors in, RawCommand/NodeStatus out, and every
// kind of bad input dropped and counted by reason.
#include "drivers/dronecan_node/dronecan_node.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <deque>
#include <limits>
#include <vector>

namespace {
using namespace canopy;
using namespace canopy::dronecan_node;
namespace dc = canopy::dronecan;

class MemoryBus final : public hal::CanBus {
 public:
  explicit MemoryBus(bool fd) : fd_(fd) {}
  hal::CanStatus send(const hal::CanFrame& f) override {
    if (fail_next_send) {
      fail_next_send = false;
      return hal::CanStatus::kBusy;
    }
    sent.push_back(f);
    return hal::CanStatus::kOk;
  }
  hal::CanStatus receive(hal::CanFrame& out) override {
    if (rx.empty()) return hal::CanStatus::kNoData;
    out = rx.front();
    rx.pop_front();
    return hal::CanStatus::kOk;
  }
  bool fd_enabled() const override { return fd_; }

  template <typename M>
  void inject(const M& msg, uint8_t source, uint64_t t_us = 0) {
    std::array<hal::CanFrame, dc::kMaxFramesPerTransfer> frames{};
    const auto n = dc::encode_message(msg, dc::kPriorityMedium, source, tid_++ & 31u,
                                      fd_ ? dc::Wire::kFd : dc::Wire::kClassic, t_us, frames);
    ASSERT_TRUE(n);
    for (std::size_t i = 0; i < *n; ++i) rx.push_back(frames[i]);
  }

  std::deque<hal::CanFrame> rx;
  std::vector<hal::CanFrame> sent;
  bool fail_next_send = false;

 private:
  bool fd_;
  uint8_t tid_ = 0;
};

// Decodes every transfer the node sent of type M.
template <typename M>
std::vector<M> sent_messages(const MemoryBus& bus) {
  dc::Reassembler rx;
  std::vector<M> out;
  for (const hal::CanFrame& f : bus.sent) {
    dc::Transfer t;
    if (rx.accept(f, 0, t) == dc::RxResult::kComplete && t.data_type_id == M::kDataTypeId) {
      M m;
      EXPECT_TRUE(dc::decode_transfer(t, m));
      EXPECT_EQ(t.source_node, kFlightControllerNodeId);
      out.push_back(m);
    }
  }
  return out;
}

dc::RawImu level_imu(uint64_t t_us) {
  dc::RawImu m;
  m.timestamp_us = t_us;
  m.integration_interval_s = 0.001f;
  m.rate_gyro_latest = {0.125f, -0.25f, 0.5f};
  m.accelerometer_latest = {0.0f, 0.5f, -9.8125f};
  return m;
}

dc::RcInput sticks(uint16_t roll, uint16_t pitch, uint16_t thr, uint16_t yaw, uint16_t arm,
                   uint16_t mode) {
  dc::RcInput m;
  m.status = dc::RcInput::kStatusQualityValid;
  m.quality = 255;
  m.count = 6;
  m.rcin = {};
  m.rcin[0] = roll;
  m.rcin[1] = pitch;
  m.rcin[2] = thr;
  m.rcin[3] = yaw;
  m.rcin[4] = arm;
  m.rcin[5] = mode;
  return m;
}

class NodeTest : public ::testing::Test {
 protected:
  MemoryBus bus{true};
  DroneCanNode node{bus};
};

TEST_F(NodeTest, RawImuBecomesImuSampleStampedWithItsTimestamp) {
  bus.inject(level_imu(123'456), kImuNodeId);
  const PollResult r = node.poll(100'000);
  EXPECT_TRUE(r.imu_received);
  EXPECT_EQ(r.imu_timestamp_us, 123'456u);
  hal::ImuSample s;
  ASSERT_EQ(node.imu().read(s), hal::ReadStatus::kNew);
  EXPECT_EQ(s.timestamp_us, 123'456u);
  EXPECT_FLOAT_EQ(s.gyro_rad_s[1], -0.25f);
  EXPECT_FLOAT_EQ(s.accel_m_s2[2], -9.8125f);
  EXPECT_NEAR(s.integration_interval_s, 0.001f, 1e-7f);
  EXPECT_EQ(node.stats().accepted_count(Input::kImu), 1u);
}

TEST_F(NodeTest, PollStopsRightAfterRawImuForLockstep) {
  bus.inject(level_imu(1000), kImuNodeId);
  dc::MagneticFieldStrength2 mag;
  mag.magnetic_field_ga = {0.25f, 0.0f, 0.375f};
  bus.inject(mag, kMagNodeId);
  node.poll(0);
  EXPECT_FALSE(bus.rx.empty()) << "frames of the next step stay queued";
  hal::MagSample ms;
  EXPECT_NE(node.magnetometer().read(ms), hal::ReadStatus::kNew);
  node.poll(1000);
  EXPECT_EQ(node.magnetometer().read(ms), hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(ms.field_gauss[2], 0.375f);
}

TEST_F(NodeTest, SensorNeverHeardReadsFault) {
  hal::ImuSample s;
  node.poll(0);
  EXPECT_EQ(node.imu().read(s), hal::ReadStatus::kFault);
  hal::PilotSticks p;
  EXPECT_EQ(node.pilot_input().read(p), hal::ReadStatus::kFault);
  EXPECT_EQ(node.age_us(Input::kImu), kNeverUs);
}

TEST_F(NodeTest, ImuReadsNoDataThenFaultOnceStale) {
  bus.inject(level_imu(10'000), kImuNodeId);
  node.poll(10'000);
  hal::ImuSample s;
  ASSERT_EQ(node.imu().read(s), hal::ReadStatus::kNew);
  node.poll(10'000 + kImuStaleUs);
  EXPECT_EQ(node.imu().read(s), hal::ReadStatus::kNoData);
  node.poll(10'000 + kImuStaleUs + 1);
  EXPECT_EQ(node.imu().read(s), hal::ReadStatus::kFault);
  EXPECT_EQ(node.age_us(Input::kImu), kImuStaleUs + 1);
}

TEST_F(NodeTest, NanGyroIsDroppedAndCountedNotClamped) {
  dc::RawImu m = level_imu(5000);
  m.rate_gyro_latest[0] = std::numeric_limits<float>::quiet_NaN();
  bus.inject(m, kImuNodeId);
  const PollResult r = node.poll(5000);
  EXPECT_FALSE(r.imu_received);
  hal::ImuSample s;
  EXPECT_NE(node.imu().read(s), hal::ReadStatus::kNew);
  EXPECT_EQ(node.stats().rejected_count(Input::kImu, Reject::kNotFinite), 1u);
  EXPECT_EQ(node.stats().accepted_count(Input::kImu), 0u);
}

TEST_F(NodeTest, ImplausibleAccelIsDroppedAsOutOfRange) {
  dc::RawImu m = level_imu(5000);
  m.accelerometer_latest[2] = -400.0f;
  bus.inject(m, kImuNodeId);
  node.poll(5000);
  EXPECT_EQ(node.stats().rejected_count(Input::kImu, Reject::kOutOfRange), 1u);
  hal::ImuSample s;
  EXPECT_NE(node.imu().read(s), hal::ReadStatus::kNew);
}

TEST_F(NodeTest, RejectedRawImuStillClosesTheLockstepStep) {
  // A hard touchdown can read beyond 16 g: the sample is dropped, but the frame's timestamp
  // must still reach the board so it answers the simulator with a RawCommand (no deadlock).
  dc::RawImu m = level_imu(7000);
  m.accelerometer_latest[2] = -400.0f;
  bus.inject(m, kImuNodeId);
  bus.inject(level_imu(8000), kImuNodeId);
  const PollResult r = node.poll(7000);
  EXPECT_FALSE(r.imu_received);
  EXPECT_TRUE(r.imu_rejected);
  EXPECT_EQ(r.rejected_imu_timestamp_us, 7000u);
  EXPECT_FALSE(bus.rx.empty()) << "poll stops after the rejected RawIMU: next step stays queued";
  const PollResult next = node.poll(8000);
  EXPECT_TRUE(next.imu_received);
  EXPECT_FALSE(next.imu_rejected);
}

TEST_F(NodeTest, TruncatedPayloadIsCountedAsBadFrame) {
  // A single-frame RawIMU with only a few payload bytes: reassembles, fails to decode.
  hal::CanFrame f;
  f.id = dc::make_message_id(dc::kPriorityMedium, dc::RawImu::kDataTypeId, kImuNodeId);
  f.fd = true;
  f.len = 8;
  f.data = {};
  f.data[7] = dc::make_tail(true, true, false, 0);
  bus.rx.push_back(f);
  node.poll(0);
  EXPECT_EQ(node.stats().rejected_count(Input::kImu, Reject::kBadFrame), 1u);
}

TEST_F(NodeTest, GarbageFramesNeverCrashAndAreCounted) {
  uint32_t seed = 12345;
  auto rnd = [&seed]() {
    seed = seed * 1664525u + 1013904223u;
    return seed >> 8;
  };
  for (int i = 0; i < 2000; ++i) {
    hal::CanFrame f;
    f.id = rnd() & 0x1FFFFFFFu;
    if (i % 3 == 0) f.id = dc::make_message_id(8, static_cast<uint16_t>(rnd() % 2 ? 1003 : 1140), 10);
    f.fd = (rnd() & 1u) != 0;
    f.len = static_cast<uint8_t>(rnd() % 65);
    for (auto& b : f.data) b = static_cast<uint8_t>(rnd());
    node.handle_frame(f, static_cast<uint64_t>(i) * 100);
  }
  EXPECT_GT(node.rx_stats().total_rejected(), 0u);
  // Still decodes a good frame afterwards.
  bus.inject(level_imu(1'000'000), kImuNodeId);
  EXPECT_TRUE(node.poll(1'000'000).imu_received);
}

TEST_F(NodeTest, UnknownTypeIsCountedByTheReassembler) {
  hal::CanFrame f;
  f.id = dc::make_message_id(dc::kPriorityMedium, 4321, 42);
  f.fd = true;
  f.len = 2;
  f.data[1] = dc::make_tail(true, true, false, 0);
  bus.rx.push_back(f);
  node.poll(0);
  EXPECT_EQ(node.rx_stats().count(dc::RxError::kUnknownType), 1u);
}

TEST_F(NodeTest, RangeValidAndNoReturnAreDelivered) {
  dc::RangeMeasurement m;
  m.reading_type = dc::RangeMeasurement::kReadingValid;
  m.sensor_type = dc::RangeMeasurement::kSensorLidar;
  m.range = 1.5f;
  bus.inject(m, kRangeNodeId);
  node.poll(1000);
  hal::RangeSample s;
  ASSERT_EQ(node.rangefinder().read(s), hal::ReadStatus::kNew);
  EXPECT_TRUE(s.valid);
  EXPECT_FLOAT_EQ(s.range_m, 1.5f);
  m.reading_type = dc::RangeMeasurement::kReadingTooFar;
  bus.inject(m, kRangeNodeId);
  node.poll(2000);
  ASSERT_EQ(node.rangefinder().read(s), hal::ReadStatus::kNew);
  EXPECT_FALSE(s.valid);
}

TEST_F(NodeTest, NegativeRangeIsRejected) {
  dc::RangeMeasurement m;
  m.reading_type = dc::RangeMeasurement::kReadingValid;
  m.range = -2.0f;
  bus.inject(m, kRangeNodeId);
  node.poll(1000);
  EXPECT_EQ(node.stats().rejected_count(Input::kRange, Reject::kOutOfRange), 1u);
}

TEST_F(NodeTest, FlowDecodedAndZeroIntervalRejected) {
  dc::FlowMeasurement m;
  m.integration_interval = 0.02f;
  m.flow_integral = {0.01f, -0.02f};
  m.rate_gyro_integral = {0.001f, 0.0f};
  m.quality = 200;
  bus.inject(m, kFlowNodeId);
  node.poll(1000);
  hal::FlowSample s;
  ASSERT_EQ(node.optical_flow().read(s), hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(s.flow_integral_rad[1], -0.02f);
  EXPECT_EQ(s.quality, 200);
  m.integration_interval = 0.0f;
  bus.inject(m, kFlowNodeId);
  node.poll(2000);
  EXPECT_EQ(node.stats().rejected_count(Input::kFlow, Reject::kOutOfRange), 1u);
  m.integration_interval = std::numeric_limits<float>::infinity();
  bus.inject(m, kFlowNodeId);
  node.poll(3000);
  EXPECT_EQ(node.stats().rejected_count(Input::kFlow, Reject::kNotFinite), 1u);
}

TEST_F(NodeTest, RcChannelsMapToSticksArmAndMode) {
  bus.inject(sticks(2000, 1250, 1500, 1000, 1900, 1750), kRcNodeId);
  node.poll(1000);
  hal::PilotSticks p;
  ASSERT_EQ(node.pilot_input().read(p), hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(p.roll, 1.0f);
  EXPECT_FLOAT_EQ(p.pitch, -0.5f);
  EXPECT_FLOAT_EQ(p.throttle, 0.5f);
  EXPECT_FLOAT_EQ(p.yaw, -1.0f);
  EXPECT_TRUE(p.arm);
  EXPECT_EQ(p.mode, hal::ModeSwitch::kPositionHold);
}

TEST_F(NodeTest, RcOutOfRangeChannelDropsTheWholeSample) {
  bus.inject(sticks(1500, 1500, 2500, 1500, 1000, 1250), kRcNodeId);
  node.poll(1000);
  hal::PilotSticks p;
  EXPECT_NE(node.pilot_input().read(p), hal::ReadStatus::kNew);
  EXPECT_EQ(node.stats().rejected_count(Input::kRc, Reject::kOutOfRange), 1u);
}

TEST_F(NodeTest, RcReceiverFailsafeFlagIsNotAFreshSample) {
  dc::RcInput m = sticks(1500, 1500, 1000, 1500, 1000, 1250);
  m.status = dc::RcInput::kStatusFailsafe;
  bus.inject(m, kRcNodeId);
  node.poll(1000);
  hal::PilotSticks p;
  EXPECT_NE(node.pilot_input().read(p), hal::ReadStatus::kNew);
  EXPECT_EQ(node.stats().rejected_count(Input::kRc, Reject::kRxFailsafe), 1u);
}

TEST_F(NodeTest, RcWithTooFewChannelsIsABadFrame) {
  dc::RcInput m = sticks(1500, 1500, 1000, 1500, 1000, 1250);
  m.count = 3;
  bus.inject(m, kRcNodeId);
  node.poll(1000);
  EXPECT_EQ(node.stats().rejected_count(Input::kRc, Reject::kBadFrame), 1u);
}

TEST(RcMapping, ModeSwitchPositionsFollowTheContract) {
  EXPECT_EQ(rc_mode(1000), hal::ModeSwitch::kRate);
  EXPECT_EQ(rc_mode(1250), hal::ModeSwitch::kAngle);
  EXPECT_EQ(rc_mode(1500), hal::ModeSwitch::kAltitudeHold);
  EXPECT_EQ(rc_mode(1750), hal::ModeSwitch::kPositionHold);
  EXPECT_EQ(rc_mode(2000), hal::ModeSwitch::kAutonomous);
  EXPECT_EQ(rc_mode(1124), hal::ModeSwitch::kRate);
  EXPECT_EQ(rc_mode(1126), hal::ModeSwitch::kAngle);
}

TEST_F(NodeTest, ArmedOutputsBecomeInt14RawCommand) {
  hal::MotorCommand cmd;
  cmd.armed = true;
  cmd.count = 4;
  cmd.output = {0.0f, 0.5f, 1.0f, 0.25f};
  node.esc_output().write(cmd);
  const auto msgs = sent_messages<dc::EscRawCommand>(bus);
  ASSERT_EQ(msgs.size(), 1u);
  ASSERT_EQ(msgs[0].count, 4);
  EXPECT_EQ(msgs[0].cmd[0], 0);
  EXPECT_EQ(msgs[0].cmd[1], 4096);
  EXPECT_EQ(msgs[0].cmd[2], 8191);
  EXPECT_EQ(msgs[0].cmd[3], 2048);
}

TEST_F(NodeTest, DisarmedSendsZeroWhateverTheOutputs) {
  hal::MotorCommand cmd;
  cmd.armed = false;
  cmd.output = {0.9f, 0.9f, 0.9f, 0.9f};
  node.esc_output().write(cmd);
  const auto msgs = sent_messages<dc::EscRawCommand>(bus);
  ASSERT_EQ(msgs.size(), 1u);
  for (std::size_t i = 0; i < 4; ++i) EXPECT_EQ(msgs[0].cmd[i], 0);
}

TEST(OutputToRaw, NanAndNegativeStopTheMotorAboveOneIsFull) {
  EXPECT_EQ(output_to_raw(std::numeric_limits<float>::quiet_NaN()), 0);
  EXPECT_EQ(output_to_raw(-0.5f), 0);
  EXPECT_EQ(output_to_raw(1.5f), 8191);
  EXPECT_EQ(output_to_raw(0.75f), 6143);
}

TEST_F(NodeTest, SendFailureIsCounted) {
  bus.fail_next_send = true;
  hal::MotorCommand cmd;
  node.esc_output().write(cmd);
  EXPECT_EQ(node.stats().tx_errors[static_cast<std::size_t>(TxError::kBusy)].value, 1u);
}

TEST_F(NodeTest, NodeStatusPublishedOncePerSecondWithUptime) {
  for (uint64_t t = 0; t <= 3'000'000; t += 1000) node.publish_node_status_if_due(t);
  const auto msgs = sent_messages<dc::NodeStatus>(bus);
  ASSERT_EQ(msgs.size(), 4u);
  EXPECT_EQ(msgs[0].uptime_sec, 0u);
  EXPECT_EQ(msgs[3].uptime_sec, 3u);
  EXPECT_EQ(msgs[3].health, dc::NodeStatus::kHealthOk);
}

TEST_F(NodeTest, HealthChangeIsPublishedWithoutWaitingForThePeriod) {
  node.publish_node_status_if_due(0);
  node.publish_node_status_if_due(100'000);
  node.set_health(dc::NodeStatus::kHealthWarning, dc::NodeStatus::kModeOperational);
  node.publish_node_status_if_due(150'000);
  node.publish_node_status_if_due(200'000);
  const auto msgs = sent_messages<dc::NodeStatus>(bus);
  ASSERT_EQ(msgs.size(), 2u);
  EXPECT_EQ(msgs[1].health, dc::NodeStatus::kHealthWarning);
}

TEST_F(NodeTest, ImmediateNodeStatusAnnouncesTheNode) {
  node.publish_node_status();
  const auto msgs = sent_messages<dc::NodeStatus>(bus);
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(msgs[0].mode, dc::NodeStatus::kModeOperational);
}

TEST_F(NodeTest, PollReportsLatestTimestampForLockstepClock) {
  dc::RangeMeasurement r;
  r.timestamp_us = 77'000;
  r.reading_type = dc::RangeMeasurement::kReadingValid;
  r.range = 1.0f;
  bus.inject(r, kRangeNodeId);
  const PollResult res = node.poll(50'000);
  EXPECT_FALSE(res.imu_received);
  EXPECT_EQ(res.latest_timestamp_us, 77'000u);
  EXPECT_EQ(node.poll(50'000).latest_timestamp_us, 0u) << "per poll, not sticky";
}

TEST_F(NodeTest, EscStatusStoredPerIndexAndBadIndexRejected) {
  dc::EscStatus s;
  s.esc_index = 2;
  s.rpm = 4200;
  s.voltage = 15.5f;
  bus.inject(s, kFirstEscNodeId + 2);
  s.esc_index = 9;
  bus.inject(s, kFirstEscNodeId + 3);
  node.poll(5000);
  EXPECT_EQ(node.esc_telemetry(2).rpm, 4200);
  EXPECT_FLOAT_EQ(node.esc_telemetry(2).voltage, 15.5f);
  EXPECT_EQ(node.stats().rejected_count(Input::kEscStatus, Reject::kOutOfRange), 1u);
}

TEST_F(NodeTest, BatteryInfoBecomesABatterySampleAndBadOnesAreRejected) {
  constexpr uint8_t kBatteryNode = 16;
  dc::BatteryInfo b;
  b.voltage = 15.25f;   // exact in float16
  b.current = 6.5f;
  b.temperature = 300.0f;
  b.state_of_charge_pct = 64;
  bus.inject(b, kBatteryNode);
  node.poll(5000);
  hal::BatterySample got;
  ASSERT_EQ(node.battery().read(got), hal::ReadStatus::kNew);
  EXPECT_FLOAT_EQ(got.voltage_v, 15.25f);
  EXPECT_FLOAT_EQ(got.current_a, 6.5f);
  EXPECT_NEAR(got.remaining, 0.64f, 1e-6f);
  EXPECT_FLOAT_EQ(got.temperature_k, 300.0f);
  EXPECT_EQ(node.battery().read(got), hal::ReadStatus::kNoData);
  // Unknown current and temperature (NaN) are allowed and read as unknown.
  b.current = std::nanf("");
  b.temperature = std::nanf("");
  bus.inject(b, kBatteryNode);
  node.poll(6000);
  ASSERT_EQ(node.battery().read(got), hal::ReadStatus::kNew);
  EXPECT_LT(got.current_a, 0.0f);
  EXPECT_LT(got.temperature_k, 0.0f);
  // A NaN voltage, a voltage beyond any pack and a charge above 100 % are refused by reason.
  b.voltage = std::nanf("");
  bus.inject(b, kBatteryNode);
  b.voltage = 500.0f;
  bus.inject(b, kBatteryNode);
  b.voltage = 15.0f;
  b.state_of_charge_pct = 120;
  bus.inject(b, kBatteryNode);
  node.poll(7000);
  EXPECT_EQ(node.battery().read(got), hal::ReadStatus::kNoData);
  EXPECT_EQ(node.stats().rejected_count(Input::kBattery, Reject::kNotFinite), 1u);
  EXPECT_EQ(node.stats().rejected_count(Input::kBattery, Reject::kOutOfRange), 2u);
  EXPECT_EQ(node.stats().accepted_count(Input::kBattery), 2u);
  // Stale after kBatteryStaleUs.
  node.poll(6000 + kBatteryStaleUs + 1);
  EXPECT_EQ(node.battery().read(got), hal::ReadStatus::kFault);
}

TEST_F(NodeTest, RemoteNodeStatusIsTracked) {
  dc::NodeStatus s;
  s.uptime_sec = 77;
  s.health = dc::NodeStatus::kHealthWarning;
  bus.inject(s, kImuNodeId);
  node.poll(9000);
  EXPECT_EQ(node.remote(kImuNodeId).uptime_sec, 77u);
  EXPECT_EQ(node.remote(kImuNodeId).health, dc::NodeStatus::kHealthWarning);
  EXPECT_EQ(node.remote(kImuNodeId).last_seen_us, 9000u);
}

TEST(NodeClassic, ClassicBusCarriesMultiFrameRawImu) {
  MemoryBus bus(false);
  DroneCanNode node(bus);
  bus.inject(level_imu(42), kImuNodeId);
  EXPECT_GT(bus.rx.size(), 1u);
  EXPECT_TRUE(node.poll(0).imu_received);
  hal::MotorCommand cmd;
  node.esc_output().write(cmd);
  ASSERT_EQ(bus.sent.size(), 1u);
  EXPECT_FALSE(bus.sent[0].fd);
}

}  // namespace
