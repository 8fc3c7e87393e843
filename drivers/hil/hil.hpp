// hil: hardware-in-the-loop over a serial link. The host sends one Sample frame per control
// step (time, IMU, sticks), preceded by an Aux frame when the magnetometer, rangefinder or
// optical flow has a new sample; the board runs the flight core in lockstep on it and answers
// one Motors frame. A Query frame asks the board for its end-of-run summary: one line
// kSummaryPrefix + JSON (the board's scheduler and network counters), then lockstep goes on.
// A Cli frame carries one line for the board's CLI; the CLI's answer comes back in Text frames
// (at most one per step, before the step's Motors frame), so the console and the lockstep
// share the one serial link without either corrupting the other (CliConsole). The same devices
// (clock set from the frame, IMU and pilot fed from it, an ESC that records) run the host-side
// reference, so both sides see identical inputs.
// Never allocates or blocks; the parser takes bytes as they come. Not for interrupts.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "firmware/hal/hal.hpp"

namespace canopy::hil {

inline constexpr uint8_t kSync = 0xA5;
inline constexpr uint8_t kSampleTag = 'S';
inline constexpr uint8_t kMotorsTag = 'M';
inline constexpr uint8_t kAuxTag = 'X';
inline constexpr uint8_t kQueryTag = 'Q';
inline constexpr uint8_t kFrameTag = 'F';
inline constexpr uint8_t kNetworkTag = 'N';
inline constexpr uint8_t kCliTag = 'C';
inline constexpr uint8_t kTextTag = 'T';
// sync, tag, t u64, gyro 3 f32, accel 3 f32, roll pitch yaw throttle f32, mode u8, arm u8, sum
inline constexpr std::size_t kSampleBytes = 2 + 8 + 12 + 12 + 16 + 2 + 1;
// sync, tag, t u64, motors 4 f32, armed u8, sum
inline constexpr std::size_t kMotorsBytes = 2 + 8 + 16 + 1 + 1;
// sync, tag, flags u8 (bit 0 mag, 1 range, 2 flow), mag t u64 + field 3 f32, range t u64 +
// f32 + valid u8, flow t u64 + interval f32 + flow 2 f32 + gyro 2 f32 + quality u8, sum
inline constexpr std::size_t kAuxBytes = 2 + 1 + (8 + 12) + (8 + 4 + 1) + (8 + 4 + 8 + 8 + 1) + 1;
// sync, tag, sum
inline constexpr std::size_t kQueryBytes = 3;
// sync, tag, bytes u32 (camera-link bytes the host has just written to the frame channel), sum
inline constexpr std::size_t kFrameBytes = 2 + 4 + 1;
// board -> host, before a step's Motors frame when the network produced an output in that step:
// sync, tag, frame capture time u64, 7 outputs f32, result u8, sum
inline constexpr std::size_t kNetworkOutputs = 7;
inline constexpr std::size_t kNetworkBytes = 2 + 8 + 4 * kNetworkOutputs + 1 + 1;
inline constexpr std::size_t kHilMotors = 4;
// host -> board, at any point of lockstep: one CLI line without its end of line:
// sync, tag, length u8 (1..kCliMaxChars), the characters, sum
inline constexpr std::size_t kCliMaxChars = 128;   // console::kLineCapacity
inline constexpr std::size_t kCliMaxBytes = 3 + kCliMaxChars + 1;
// board -> host, before a step's Motors frame while the CLI has output pending: sync, tag,
// length u8 (1..kTextMaxChars), the characters, sum. 64 characters a step keep the serial
// traffic of a step with text within 2x that of a plain step (~81 bytes).
inline constexpr std::size_t kTextMaxChars = 64;
inline constexpr std::size_t kTextMaxBytes = 3 + kTextMaxChars + 1;
// Bytes of a Cli or Text frame whose length byte is `len` (0: a length out of range).
std::size_t cli_frame_bytes(uint8_t len);
std::size_t text_frame_bytes(uint8_t len);
// The board's answer to a Query frame: this prefix, one JSON object, "\r\n".
inline constexpr char kSummaryPrefix[] = "HIL-SUMMARY ";
// Sent by the host at boot (before the board starts its core) to select HIL mode.
inline constexpr char kRequest[] = "HIL\r";
// The same with honest deadlines (Devices::Clock::end_step): for an emulator whose virtual
// clock stands for the chip's (QEMU -icount), where the board's own time per step means something.
inline constexpr char kRequestDeadline[] = "HILD\r";
// Deadlines, and camera frames over the emulator's frame channel (ARM semihosting: the board
// reads the host file named after the first space of QEMU's -append line; Frame frames say how
// many bytes the host has written there). Emulator only: a semihosting call faults on silicon.
inline constexpr char kRequestFrames[] = "HILDF\r";
// CLI line both sides apply after init: a short gyro calibration keeps the HIL run (and the
// test) short; QEMU's serial model moves ~5 kB/s.
inline constexpr char kSetup[] = "set gyro_cal_ms = 100";

struct Sample {
  uint64_t t_us = 0;
  std::array<float, 3> gyro_rad_s{};
  std::array<float, 3> accel_m_s2{};
  hal::PilotSticks sticks{};
};
// The slower sensors, each present only when it has a new sample since the last Aux frame.
struct Aux {
  bool has_mag = false, has_range = false, has_flow = false;
  hal::MagSample mag{};
  hal::RangeSample range{};
  hal::FlowSample flow{};
};
struct NetworkOutput {
  uint64_t frame_us = 0;
  std::array<float, kNetworkOutputs> v{};
  uint8_t result = 0;
};
struct Motors {
  uint64_t t_us = 0;
  std::array<float, kHilMotors> output{};
  bool armed = false;
};

void encode(const Sample& s, std::span<uint8_t, kSampleBytes> out);
void encode(const Motors& m, std::span<uint8_t, kMotorsBytes> out);
void encode(const Aux& a, std::span<uint8_t, kAuxBytes> out);
void encode_query(std::span<uint8_t, kQueryBytes> out);
void encode_frame(uint32_t bytes, std::span<uint8_t, kFrameBytes> out);
void encode(const NetworkOutput& n, std::span<uint8_t, kNetworkBytes> out);
bool decode(std::span<const uint8_t, kNetworkBytes> in, NetworkOutput& out);
bool decode(std::span<const uint8_t, kMotorsBytes> in, Motors& out);
// Returns the frame's size, 0 when the line is empty or longer than kCliMaxChars.
std::size_t encode_cli(std::string_view line, std::span<uint8_t, kCliMaxBytes> out);
// Returns the frame's size, 0 when text is empty or longer than kTextMaxChars.
std::size_t encode_text(std::string_view text, std::span<uint8_t, kTextMaxBytes> out);
// A whole Text frame (its size from text_frame_bytes()); text views into `in`. False on a bad
// sync, tag, length or checksum.
bool decode_text(std::span<const uint8_t> in, std::string_view& text);

// Byte-wise parser of the host's frames (Sample, Aux, Query, Frame, Cli): resynchronises on
// kSync, drops frames whose checksum, tag, length, mode or flags byte is wrong (counted).
class SampleParser {
 public:
  // Returns true when b completed a valid Sample frame (then sample() holds it). A completed
  // Aux or Query frame returns false and is taken with take_aux() / take_query().
  bool push(uint8_t b);
  const Sample& sample() const { return sample_; }
  // True once per valid Aux frame (out = its contents).
  bool take_aux(Aux& out);
  // True once per valid Query frame.
  bool take_query();
  // True once per valid Frame frame (bytes = its count).
  bool take_frame(uint32_t& bytes);
  // True once per valid Cli frame (line views into the parser: valid until the next push()).
  bool take_cli(std::string_view& line);
  uint32_t bad_frames() const { return bad_; }

 private:
  std::size_t expected() const;
  static constexpr std::size_t kLongestFrame = kAuxBytes > kCliMaxBytes ? kAuxBytes : kCliMaxBytes;
  std::array<uint8_t, kLongestFrame> buf_{};
  std::array<char, kCliMaxChars> cli_{};
  std::size_t cli_len_ = 0;
  bool cli_ready_ = false;
  std::size_t n_ = 0;
  Sample sample_{};
  Aux aux_{};
  bool aux_ready_ = false;
  bool query_ready_ = false;
  bool frame_ready_ = false;
  uint32_t frame_bytes_ = 0;
  uint32_t bad_ = 0;
};

// The board's console in HIL mode, between the CLI and the link: lines from Cli frames are read
// by the CLI's own scheduler job (as typed characters, each line ended by '\r'); what the CLI
// writes waits in a ring and leaves kTextMaxChars at a time in Text frames (take_text(), once
// per step). Never blocks: input past kRxCapacity or output past kTxCapacity is dropped and
// counted (rx_dropped(), tx_dropped()), never overwritten.
class CliConsole final : public hal::Console {
 public:
  static constexpr std::size_t kRxCapacity = 256;   // one longest line and its '\r', and more
  static_assert(kRxCapacity > kCliMaxChars);
  // The longest burst one CLI job writes (console::Cli's chunked output: a row, its prompt) is
  // well under this; a step drains kTextMaxChars, a CLI job runs every 20 steps.
  static constexpr std::size_t kTxCapacity = 2048;
  // Powers of two: the free-running indices stay consistent modulo the capacity when they wrap.
  static_assert((kRxCapacity & (kRxCapacity - 1)) == 0 && (kTxCapacity & (kTxCapacity - 1)) == 0);

  // Queues a line (and its '\r') for the CLI; false (counted) when it does not fit.
  bool push_line(std::string_view line);
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  // Encodes the next pending output (up to kTextMaxChars) as a Text frame; 0 when none.
  std::size_t take_text(std::span<uint8_t, kTextMaxBytes> out);
  // The next pending output as plain characters (up to out.size()); 0 when none.
  std::size_t take_output(std::span<char> out);
  // Forgets pending output (what the CLI wrote before the host could read it).
  void discard_output() { tx_head_ = tx_tail_ = 0; }
  std::size_t pending_output() const { return tx_head_ - tx_tail_; }
  uint32_t rx_dropped() const { return rx_dropped_; }
  uint32_t tx_dropped() const { return tx_dropped_; }

 private:
  std::array<char, kRxCapacity> rx_{};
  std::array<char, kTxCapacity> tx_{};
  std::size_t rx_head_ = 0, rx_tail_ = 0;   // free-running; index modulo capacity
  std::size_t tx_head_ = 0, tx_tail_ = 0;
  uint32_t rx_dropped_ = 0, tx_dropped_ = 0;
};

// The devices a HIL step feeds. apply() sets the clock and queues the IMU sample and sticks.
class Devices {
 public:
  // Lockstep time: each Sample's time, never backwards. With end_step() (deadline mode, as
  // canopy-fw's DeadlineClock) step k starts at b_k = max(t_k, b_{k-1} + w_{k-1}), w the board's
  // own time for the step before; a step that starts after its sample time counts as late, and
  // the scheduler then sees its chain start late as on the chip.
  class Clock final : public hal::Clock {
   public:
    uint64_t now_us() const override { return t_; }
    void set(uint64_t t);
    void end_step(uint64_t work_us) { busy_until_ = t_ + work_us; }
    uint64_t late_steps() const { return late_steps_; }
    uint64_t max_lateness_us() const { return max_late_us_; }
   private:
    uint64_t t_ = 0;
    uint64_t busy_until_ = 0;
    uint64_t late_steps_ = 0;
    uint64_t max_late_us_ = 0;
  };
  class Imu final : public hal::Imu {
   public:
    hal::ReadStatus read(hal::ImuSample& out) override;
    hal::ImuSample sample{};
    bool fresh = false;
    uint64_t last_t_ = 0;
  };
  class Mag final : public hal::Magnetometer {
   public:
    hal::ReadStatus read(hal::MagSample& out) override;
    hal::MagSample sample{};
    bool fresh = false;
  };
  class Range final : public hal::RangeFinder {
   public:
    hal::ReadStatus read(hal::RangeSample& out) override;
    hal::RangeSample sample{};
    bool fresh = false;
  };
  class Flow final : public hal::OpticalFlow {
   public:
    hal::ReadStatus read(hal::FlowSample& out) override;
    hal::FlowSample sample{};
    bool fresh = false;
  };
  class Pilot final : public hal::PilotInput {
   public:
    hal::ReadStatus read(hal::PilotSticks& out) override;
    hal::PilotSticks sticks{};
    bool fresh = false;
  };
  // Records the last command and forwards it (to the board's real outputs, or nowhere).
  class Esc final : public hal::EscOutput {
   public:
    explicit Esc(hal::EscOutput* forward) : forward_(forward) {}
    void write(const hal::MotorCommand& cmd) override;
    hal::MotorCommand last{};
   private:
    hal::EscOutput* forward_;
  };

  explicit Devices(hal::EscOutput* forward = nullptr) : esc(forward) {}
  void apply(const Sample& s);
  void apply(const Aux& a);
  Motors motors() const;

  Clock clock;
  Imu imu;
  Mag mag;
  Range range;
  Flow flow;
  Pilot pilot;
  Esc esc;
};

}  // namespace canopy::hil
