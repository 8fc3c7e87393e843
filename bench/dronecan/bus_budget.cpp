// bus_budget: the SITL bus traffic (TEAM contract rates) encoded with the real codec, and the
// wire time of every frame (worst-case bit stuffing) for classic CAN and CAN FD bit rates.
//   build/<dir>/bench/dronecan/bus_budget
#include <cstdio>
#include <vector>

#include "drivers/socketcan/socketcan.hpp"
#include "firmware/dronecan/dronecan.hpp"

namespace dc = canopy::dronecan;
namespace sc = canopy::socketcan;
using canopy::hal::CanFrame;

namespace {

struct Row {
  const char* name;
  double rate_hz;     // transfers per second on the bus (all publishers together)
  std::size_t frames;
  uint64_t wire_ns;   // per transfer
};

template <typename M>
Row row(const char* name, double rate_hz, const M& msg, dc::Wire wire, const sc::Bitrate& br) {
  std::vector<CanFrame> frames(dc::kMaxFramesPerTransfer);
  auto n = dc::encode_message(msg, dc::kPriorityHigh, 10, 0, wire, 0, frames);
  Row r{name, rate_hz, n ? *n : 0, 0};
  for (std::size_t i = 0; i < r.frames; ++i) r.wire_ns += sc::frame_wire_ns(frames[i], br);
  return r;
}

double print_budget(const char* title, dc::Wire wire, const sc::Bitrate& br, double imu_hz) {
  dc::RawImu imu;
  dc::EscRawCommand cmd;
  cmd.count = 4;
  dc::MagneticFieldStrength2 mag;
  dc::RangeMeasurement range;
  dc::FlowMeasurement flow;
  dc::RcInput rc;
  rc.count = 6;
  dc::EscStatus esc;
  dc::NodeStatus ns;
  const Row rows[] = {
      row("ahrs.RawIMU", imu_hz, imu, wire, br),
      row("esc.RawCommand (4 ESC)", imu_hz, cmd, wire, br),
      row("ahrs.MagneticFieldStrength2", 100, mag, wire, br),
      row("range_sensor.Measurement", 50, range, wire, br),
      row("flow.Measurement", 50, flow, wire, br),
      row("rc.RCInput (6 ch)", 50, rc, wire, br),
      row("esc.Status (4 ESC x 50 Hz)", 200, esc, wire, br),
      row("NodeStatus (10 nodes x 1 Hz)", 10, ns, wire, br),
  };
  std::printf("\n%s\n", title);
  std::printf("| message | rate Hz | frames | wire us/transfer | load %% |\n|---|---:|---:|---:|---:|\n");
  double total = 0;
  for (const Row& r : rows) {
    const double load = r.rate_hz * static_cast<double>(r.wire_ns) * 1e-9;
    total += load;
    std::printf("| %s | %.0f | %zu | %.1f | %.2f |\n", r.name, r.rate_hz, r.frames,
                static_cast<double>(r.wire_ns) / 1000.0, 100.0 * load);
  }
  std::printf("| **total** | | | | **%.2f** %s |\n", 100.0 * total, total < 0.6 ? "(< 60 %: OK)" : "(OVER the 60 % budget)");
  return total;
}

}  // namespace

int main() {
  std::printf("Bus-load budget: frame wire time with worst-case bit stuffing (extended IDs).\n");
  print_budget("Classic CAN 1 Mbit/s, IMU + ESC command at 1 kHz", dc::Wire::kClassic, {1'000'000, 1'000'000}, 1000);
  print_budget("Classic CAN 1 Mbit/s, IMU + ESC command at 250 Hz", dc::Wire::kClassic, {1'000'000, 1'000'000}, 250);
  print_budget("CAN FD 1 Mbit/s arbitration, 5 Mbit/s data, 1 kHz", dc::Wire::kFd, {1'000'000, 5'000'000}, 1000);
  print_budget("CAN FD 1 Mbit/s arbitration, 2 Mbit/s data, 1 kHz", dc::Wire::kFd, {1'000'000, 2'000'000}, 1000);
  print_budget("CAN FD 500 kbit/s arbitration, 2 Mbit/s data, 1 kHz", dc::Wire::kFd, {500'000, 2'000'000}, 1000);
  return 0;
}
