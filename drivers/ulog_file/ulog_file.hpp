// ulog_file: a ulog::Sink that writes a .ulg file with POSIX write(2) and makes it durable
// with fdatasync(2) at most every kSyncIntervalNs of wall time. Every write() reaches the
// kernel before it returns, so a process killed with SIGKILL leaves everything the logger
// drained; only power loss can cost more (up to one sync interval).
// Full disk (ENOSPC) and the file size limit (EFBIG; open() ignores SIGXFSZ so that the limit
// fails the write instead of killing the vehicle) map to Error::kSinkFull, anything else to
// kSinkIo; errno_value() keeps the cause. Host and Linux boards; no heap, no exceptions.
#pragma once

#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/ulog/ulog.hpp"

namespace canopy::ulog_file {

inline constexpr int64_t kSyncIntervalNs = 100'000'000;   // at most one fdatasync per 100 ms
inline constexpr int kMaxWriteRetries = 16;              // EINTR / short writes per write()

class FileSink final : public ulog::Sink {
 public:
  FileSink() = default;
  FileSink(const FileSink&) = delete;
  FileSink& operator=(const FileSink&) = delete;
  ~FileSink() override { close(); }

  // Creates or truncates `path` (mode 0644). kSinkIo with errno_value() on failure.
  Status<ulog::Error> open(const char* path);
  Status<ulog::Error> write(std::span<const uint8_t> bytes) override;
  Status<ulog::Error> flush() override;   // fdatasync, rate-limited by wall time
  void close();
  bool is_open() const { return fd_ >= 0; }
  int errno_value() const { return errno_; }
  uint32_t syncs() const { return syncs_; }

 private:
  int fd_ = -1;
  int errno_ = 0;
  int64_t last_sync_ns_ = 0;
  uint32_t syncs_ = 0;
};

}  // namespace canopy::ulog_file
