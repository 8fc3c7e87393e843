// ulog_file: see ulog_file.hpp.
#include "drivers/ulog_file/ulog_file.hpp"

#include <cerrno>
#include <csignal>
#include <ctime>
#include <fcntl.h>
#include <unistd.h>

namespace canopy::ulog_file {
namespace {

constexpr int64_t kNsPerS = 1'000'000'000;

int64_t monotonic_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * kNsPerS + ts.tv_nsec;
}

ulog::Error from_errno(int e) {
  return (e == ENOSPC || e == EFBIG || e == EDQUOT) ? ulog::Error::kSinkFull : ulog::Error::kSinkIo;
}

}  // namespace

Status<ulog::Error> FileSink::open(const char* path) {
  close();
  // Past RLIMIT_FSIZE the kernel sends SIGXFSZ, whose default action ends the process; ignored,
  // the write fails with EFBIG and the logger stops while the vehicle keeps flying.
  std::signal(SIGXFSZ, SIG_IGN);
  fd_ = ::open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    errno_ = errno;
    return unexpected(ulog::Error::kSinkIo);
  }
  errno_ = 0;
  last_sync_ns_ = monotonic_ns();
  return {};
}

Status<ulog::Error> FileSink::write(std::span<const uint8_t> bytes) {
  if (fd_ < 0) return unexpected(ulog::Error::kSinkClosed);
  std::size_t done = 0;
  for (int attempt = 0; attempt < kMaxWriteRetries && done < bytes.size(); ++attempt) {
    const ssize_t n = ::write(fd_, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<std::size_t>(n);
    } else if (n < 0 && errno != EINTR) {
      errno_ = errno;
      return unexpected(from_errno(errno_));
    }
  }
  if (done < bytes.size()) {   // the kernel kept taking less than asked: treat as full
    errno_ = ENOSPC;
    return unexpected(ulog::Error::kSinkFull);
  }
  return {};
}

Status<ulog::Error> FileSink::flush() {
  if (fd_ < 0) return unexpected(ulog::Error::kSinkClosed);
  const int64_t now = monotonic_ns();
  if (now - last_sync_ns_ < kSyncIntervalNs) return {};
  last_sync_ns_ = now;
  if (::fdatasync(fd_) != 0 && errno != EINVAL) {   // EINVAL: a pipe or special file, nothing to sync
    errno_ = errno;
    return unexpected(from_errno(errno_));
  }
  syncs_++;
  return {};
}

void FileSink::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

}  // namespace canopy::ulog_file
