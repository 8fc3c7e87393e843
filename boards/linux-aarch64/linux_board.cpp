#include "boards/linux-aarch64/linux_board.hpp"

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>

namespace canopy::boards::linux_aarch64 {

namespace {
uint64_t monotonic_us() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<uint64_t>(ts.tv_sec) * 1'000'000u + static_cast<uint64_t>(ts.tv_nsec) / 1000u;
}
}  // namespace

MonotonicClock::MonotonicClock() : origin_us_(monotonic_us()) {}

uint64_t MonotonicClock::now_us() const { return monotonic_us() - origin_us_; }

StdioConsole::StdioConsole() {
  const int flags = fcntl(STDIN_FILENO, F_GETFL);
  if (flags >= 0) fcntl(STDIN_FILENO, F_SETFL, flags | O_NONBLOCK);
}

std::size_t StdioConsole::read(std::span<char> out) {
  if (eof_ || out.empty()) return 0;
  const ssize_t n = ::read(STDIN_FILENO, out.data(), out.size());
  if (n == 0) eof_ = true;
  return n > 0 ? static_cast<std::size_t>(n) : 0;
}

void StdioConsole::write(std::span<const char> text) {
  std::size_t done = 0;
  // Bounded: stdout may be non-blocking when it shares the terminal with stdin.
  for (int attempt = 0; attempt < 1000 && done < text.size(); ++attempt) {
    const ssize_t n = ::write(STDOUT_FILENO, text.data() + done, text.size() - done);
    if (n > 0) done += static_cast<std::size_t>(n);
    else if (n < 0 && errno != EAGAIN && errno != EINTR) return;
  }
}

bool FileStorage::open(const char* path, Error* error) {
  image_.fill(std::byte{0xFF});
  fd_ = ::open(path, O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    if (error) *error = Error::kOpen;
    return false;
  }
  const ssize_t n = ::pread(fd_, image_.data(), kSize, 0);
  if (n < 0) {
    if (error) *error = Error::kRead;
    return false;
  }
  if (static_cast<std::size_t>(n) < kSize) {
    // New (or truncated) file: write the erased remainder so the file has its full size.
    const std::size_t have = static_cast<std::size_t>(n);
    if (::pwrite(fd_, image_.data() + have, kSize - have, static_cast<off_t>(have)) !=
        static_cast<ssize_t>(kSize - have)) {
      if (error) *error = Error::kOpen;
      return false;
    }
    if (have != 0 && error) *error = Error::kShortFile;
  }
  return true;
}

FileStorage::~FileStorage() {
  if (fd_ >= 0) ::close(fd_);
}

bool FileStorage::read(std::size_t offset, std::span<std::byte> out) {
  if (offset > kSize || out.size() > kSize - offset) return false;
  std::memcpy(out.data(), image_.data() + offset, out.size());
  return true;
}

bool FileStorage::write(std::size_t offset, std::span<const std::byte> data) {
  if (fd_ < 0 || offset > kSize || data.size() > kSize - offset) return false;
  std::memcpy(image_.data() + offset, data.data(), data.size());
  const ssize_t n = ::pwrite(fd_, data.data(), data.size(), static_cast<off_t>(offset));
  if (n != static_cast<ssize_t>(data.size())) return false;
  return ::fdatasync(fd_) == 0;
}

RealtimeResult make_realtime(int priority) {
  RealtimeResult r;
  sched_param sp{};
  sp.sched_priority = priority;
  const int e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
  r.fifo = e == 0;
  r.locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
  if (r.fifo) {
    std::snprintf(r.message.data(), r.message.size(), "real-time: SCHED_FIFO priority %d%s",
                  priority, r.locked ? ", memory locked" : ", memory NOT locked (mlockall refused)");
  } else {
    std::snprintf(r.message.data(), r.message.size(),
                  "real-time: SCHED_FIFO not permitted (%s); running SCHED_OTHER. Run as root, "
                  "or grant CAP_SYS_NICE / an rtprio limit",
                  std::strerror(e));
  }
  return r;
}

}  // namespace canopy::boards::linux_aarch64
