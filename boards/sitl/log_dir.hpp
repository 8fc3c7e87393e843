// log_dir: canopy-fw's logs for MAVLink log download, a gcs::LogStore over one folder: every
// regular *.ulg file directly in it, sorted by name (canopy fly names logs by date and time, so
// ids go oldest first), except the file this process is writing (its --ulog FILE: a log still
// growing is never served, as PX4 serves none while its logger writes). The folder is --log-dir
// DIR, else the folder of --ulog FILE. Reads are one pread(2) of at most 90 bytes; LOG_ERASE
// unlinks the listed files. Host only (POSIX); no exceptions.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "firmware/gcs/gcs.hpp"

namespace canopy::boards::sitl {

class LogDirectory final : public gcs::LogStore {
 public:
  static constexpr uint16_t kMaxLogs = 1000;   // more files than this: the oldest kMaxLogs

  LogDirectory() = default;
  LogDirectory(const LogDirectory&) = delete;
  LogDirectory& operator=(const LogDirectory&) = delete;
  ~LogDirectory() { close_file(); }

  // `dir` must be a readable folder; `writing` (may be empty) is the log this process writes.
  // false with `error` naming the folder and the cause.
  bool open(const std::string& dir, const std::string& writing, std::string& error);
  bool is_open() const { return !dir_.empty(); }
  const std::string& dir() const { return dir_; }

  uint16_t refresh() override;
  uint16_t count() const override { return static_cast<uint16_t>(logs_.size()); }
  bool entry(uint16_t id, Entry& out) const override;
  int32_t read(uint16_t id, uint32_t ofs, std::span<uint8_t> out) override;
  const char* erase_all() override;
  void end() override { close_file(); }

 private:
  struct Log {
    std::string path;
    Entry entry;
  };
  void close_file();

  std::string dir_;
  std::string writing_;          // realpath of the file being written ("" if none)
  std::vector<Log> logs_;
  int fd_ = -1;
  uint16_t fd_id_ = 0;
  std::string erase_error_;
};

}  // namespace canopy::boards::sitl
