// boards/sitl: the firmware as a SITL process (`canopy-fw`). The board is plumbing only: a
// lockstep clock that follows RawIMU timestamps, a file-backed hal::Storage for --params, the
// CLI transport on stdio or a Unix socket, and flag parsing. The flight logic is FlightCore.
// Host/POSIX only. Nothing here allocates per frame.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "firmware/hal/hal.hpp"

namespace canopy::boards::sitl {

// ---- flags ---------------------------------------------------------------------------------
enum class ConsoleKind : uint8_t { kStdio, kUnix, kNone };

struct Options {
  std::string bus;                 // --bus vcan0 | local:NAME (required)
  ConsoleKind console = ConsoleKind::kStdio;
  std::string console_path;        // --console unix:PATH
  std::string params_file;         // --params FILE (empty: parameters live in memory only)
  uint32_t loop_rate_hz = 1000;    // --loop-rate HZ (gyro loop; the RawIMU rate under lockstep)
  bool help = false;
};

struct ParseResult {
  bool ok = false;
  Options options;
  std::string error;               // one line naming the bad flag or value
};

// Parses argv (argv[0] is skipped). Never exits; main() prints error + usage and exits 2.
ParseResult parse_options(int argc, const char* const* argv);
const char* usage();

// ---- clock ---------------------------------------------------------------------------------
// Lockstep clock: the time of the latest RawIMU (set by the board loop). Never goes backwards.
class LockstepClock final : public hal::Clock {
 public:
  uint64_t now_us() const override { return now_us_; }
  void advance_to(uint64_t t_us) {
    if (t_us > now_us_) now_us_ = t_us;
  }

 private:
  uint64_t now_us_ = 0;
};

// ---- storage -------------------------------------------------------------------------------
// Storage of kSize bytes mirrored in a file. A missing file reads as erased (0xFF); a file of
// another size is reported by open() and treated as erased (the params store then says the
// image was empty/corrupt and uses defaults). write() updates the file at once (flushed).
class FileStorage final : public hal::Storage {
 public:
  static constexpr std::size_t kSize = 8192;
  // Returns false with a message when the file cannot be read or created.
  bool open(const std::string& path, std::string& message);
  std::size_t size() const override { return kSize; }
  bool read(std::size_t offset, std::span<std::byte> out) override;
  bool write(std::size_t offset, std::span<const std::byte> data) override;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::array<std::byte, kSize> bytes_{};
  bool open_ = false;
};

// ---- console -------------------------------------------------------------------------------
// CLI transport over a file descriptor pair (stdio) or a Unix stream socket that accepts one
// client at a time (the TUI pane connects, disconnects, reconnects). Non-blocking both ways.
class PosixConsole final : public hal::Console {
 public:
  PosixConsole() = default;
  ~PosixConsole() override;
  PosixConsole(const PosixConsole&) = delete;
  PosixConsole& operator=(const PosixConsole&) = delete;

  bool open_stdio(std::string& message);
  bool open_unix(const std::string& path, std::string& message);
  std::size_t read(std::span<char> out) override;
  void write(std::span<const char> text) override;
  bool connected() const { return out_fd_ >= 0; }
  // A client (or stdin) is attached and has text pending or hung up; listening fd otherwise.
  int poll_fd() const { return in_fd_ >= 0 ? in_fd_ : listen_fd_; }

 private:
  void accept_client();
  void drop_client();
  int listen_fd_ = -1;
  int in_fd_ = -1;
  int out_fd_ = -1;
  bool is_socket_ = false;
  std::string path_;
};

}  // namespace canopy::boards::sitl
