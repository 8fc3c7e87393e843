#include "boards/host/host.hpp"

#include <poll.h>
#include <unistd.h>

#include <chrono>
#include <cstring>

namespace canopy::boards::host {

namespace {
int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

MonotonicClock::MonotonicClock() : origin_ns_(steady_ns()) {}

uint64_t MonotonicClock::now_us() const {
  return static_cast<uint64_t>((steady_ns() - origin_ns_) / 1000);
}

bool MemoryStorage::read(std::size_t offset, std::span<std::byte> out) {
  if (failing_ || offset > kSize || out.size() > kSize - offset) return false;
  std::memcpy(out.data(), bytes_.data() + offset, out.size());
  return true;
}

bool MemoryStorage::write(std::size_t offset, std::span<const std::byte> data) {
  if (failing_ || offset > kSize || data.size() > kSize - offset) return false;
  std::memcpy(bytes_.data() + offset, data.data(), data.size());
  return true;
}

std::size_t BufferConsole::read(std::span<char> out) {
  const std::size_t left = input_.size() - pos_;
  const std::size_t n = left < out.size() ? left : out.size();
  std::memcpy(out.data(), input_.data() + pos_, n);
  pos_ += n;
  return n;
}

StdioConsole::StdioConsole() = default;

std::size_t StdioConsole::read(std::span<char> out) {
  if (eof_ || out.empty()) return 0;
  pollfd p{STDIN_FILENO, POLLIN, 0};
  if (::poll(&p, 1, 0) <= 0) return 0;
  if ((p.revents & (POLLIN | POLLHUP)) == 0) return 0;
  const ssize_t n = ::read(STDIN_FILENO, out.data(), out.size());
  if (n <= 0) {
    eof_ = true;
    return 0;
  }
  return static_cast<std::size_t>(n);
}

void StdioConsole::write(std::span<const char> text) {
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(STDOUT_FILENO, text.data() + done, text.size() - done);
    if (n <= 0) return;
    done += static_cast<std::size_t>(n);
  }
}

}  // namespace canopy::boards::host
