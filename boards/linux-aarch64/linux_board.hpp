// linux-aarch64 board pieces (a Raspberry Pi 4 class computer with a CAN HAT): the POSIX
// hal devices the firmware process needs besides the DroneCAN node: a CLOCK_MONOTONIC clock,
// the CLI on stdin/stdout, parameters in a file, the real-time thread setup, and the network's
// int8 model read from a file (ModelFile) with the camera spec parser (v4l2:PATH | slot:NAME).
// Linux only. FileStorage and ModelFile allocate only in open()/load() (init); nothing throws.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "nn/engine/engine.hpp"
#include "nn/format/format.hpp"

#include "firmware/hal/hal.hpp"

namespace canopy::boards::linux_aarch64 {

// CLOCK_MONOTONIC microseconds since the clock was constructed (board uptime).
class MonotonicClock final : public hal::Clock {
 public:
  MonotonicClock();
  uint64_t now_us() const override;

 private:
  uint64_t origin_us_ = 0;
};

// The board clock disciplined by the CAN IMU: DroneCAN samples carry their node's timestamps
// (canopy-sim's simulated time, a CAN IMU's uptime). now_us() = the newest RawIMU timestamp plus
// the monotonic time since it came, at most kMaxLeadUs ahead of it, and never backwards: sample
// times are never in the board's future, and a slow sender (a simulator under load) slows the
// board down with it instead of leaving every sample stale. Before the first RawIMU: 0.
class ImuDisciplinedClock final : public hal::Clock {
 public:
  static constexpr uint64_t kMaxLeadUs = 2000;   // two 1 kHz IMU periods
  explicit ImuDisciplinedClock(const MonotonicClock& mono) : mono_(mono) {}
  void on_imu(uint64_t timestamp_us);
  uint64_t now_us() const override;
  bool synced() const { return synced_; }

 private:
  const MonotonicClock& mono_;
  bool synced_ = false;
  uint64_t imu_us_ = 0;        // the newest RawIMU timestamp
  uint64_t imu_mono_us_ = 0;   // monotonic time it came
  mutable uint64_t last_us_ = 0;
};

// Non-blocking stdin (read) and stdout (write). eof() once stdin has closed.
class StdioConsole final : public hal::Console {
 public:
  StdioConsole();
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  bool eof() const { return eof_; }

 private:
  bool eof_ = false;
};

// Parameters in a file of kSize bytes (created erased, 0xFF, when missing). Reads come from a
// copy in memory; every write goes to the file at once (pwrite + fdatasync), so a power cut
// loses at most the write in progress. A missing directory or unwritable file is reported by
// open() and by write() returning false.
class FileStorage final : public hal::Storage {
 public:
  static constexpr std::size_t kSize = 4096;
  enum class Error : uint8_t { kOpen, kRead, kShortFile };
  // Opens (or creates) path. On kShortFile the content is kept and the rest reads erased.
  bool open(const char* path, Error* error = nullptr);
  ~FileStorage() override;

  std::size_t size() const override { return kSize; }
  bool read(std::size_t offset, std::span<std::byte> out) override;
  bool write(std::size_t offset, std::span<const std::byte> data) override;
  bool is_open() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
  std::array<std::byte, kSize> image_{};
};

// Real-time scheduling for the calling thread: SCHED_FIFO at `priority` and memory locked.
// Returns a one-line description of what was obtained (or why not), never fails the process.
struct RealtimeResult {
  bool fifo = false;
  bool locked = false;
  std::array<char, 200> message{};
};
RealtimeResult make_realtime(int priority);

// An int8 .mtrl model read whole from a file, validated (nn::format::decode: CRC, topology,
// preset) and an Int8Engine prepared on an arena of its preset's size. Both buffers are
// allocated once in load() and freed by the destructor.
class ModelFile {
 public:
  ModelFile() = default;
  ~ModelFile();
  ModelFile(const ModelFile&) = delete;
  ModelFile& operator=(const ModelFile&) = delete;
  // False with a one-line reason naming the file (missing, empty, not a model, corrupt, refused).
  bool load(const char* path, std::span<char> why);
  nn::Int8Engine& engine() { return engine_; }
  const nn::Preset& preset() const { return *preset_; }
  std::size_t file_bytes() const { return file_size_; }
  std::size_t arena_bytes() const { return arena_size_; }

 private:
  std::byte* file_ = nullptr;
  std::byte* arena_ = nullptr;
  std::size_t file_size_ = 0;
  std::size_t arena_size_ = 0;
  const nn::Preset* preset_ = nullptr;
  nn::format::ModelView view_{};
  nn::Int8Engine engine_;
};

// --camera SPEC: "v4l2:/dev/videoN" (a capture device) or "slot:NAME" (the SITL camera slot
// /dev/shm/canopy-cam-NAME that canopy-sim --camera writes). parse_camera() returns false for
// anything else or an empty path/name.
enum class CameraKind : uint8_t { kNone, kV4l2, kSlot };
struct CameraSpec {
  CameraKind kind = CameraKind::kNone;
  const char* target = nullptr;   // the device path or slot name (points into the flag)
};
bool parse_camera(const char* spec, CameraSpec& out);

}  // namespace canopy::boards::linux_aarch64
