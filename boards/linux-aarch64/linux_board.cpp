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
#include <new>
#include <string_view>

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

void ImuDisciplinedClock::on_imu(uint64_t timestamp_us) {
  if (synced_ && timestamp_us <= imu_us_) return;   // old or repeated sample: no new time
  synced_ = true;
  imu_us_ = timestamp_us;
  imu_mono_us_ = mono_.now_us();
}

uint64_t ImuDisciplinedClock::now_us() const {
  if (!synced_) return last_us_;
  const uint64_t since = mono_.now_us() - imu_mono_us_;
  const uint64_t t = imu_us_ + (since < kMaxLeadUs ? since : kMaxLeadUs);
  if (t > last_us_) last_us_ = t;
  return last_us_;
}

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

// ---- the network's model ----------------------------------------------------------------
namespace {
std::byte* aligned_bytes(std::size_t n) {
  return static_cast<std::byte*>(
      ::operator new[](n == 0 ? 1 : n, std::align_val_t{nn::kArenaAlignment}, std::nothrow));
}
void free_aligned(std::byte* p) {
  if (p != nullptr) ::operator delete[](p, std::align_val_t{nn::kArenaAlignment});
}
}  // namespace

ModelFile::~ModelFile() {
  free_aligned(file_);
  free_aligned(arena_);
}

bool ModelFile::load(const char* path, std::span<char> why) {
  auto fail = [&](const char* what, const char* detail) {
    std::snprintf(why.data(), why.size(), "--model %s: %s%s%s", path, what,
                  detail[0] != '\0' ? ": " : "", detail);
    return false;
  };
  if (file_ != nullptr) return fail("a model is already loaded", "");
  std::FILE* f = std::fopen(path, "rb");
  if (f == nullptr) return fail("cannot open", std::strerror(errno));
  const bool sized = std::fseek(f, 0, SEEK_END) == 0;
  const long size = sized ? std::ftell(f) : -1;
  if (size <= 0 || std::fseek(f, 0, SEEK_SET) != 0) {
    std::fclose(f);
    return fail("empty or unreadable file", "");
  }
  file_size_ = static_cast<std::size_t>(size);
  file_ = aligned_bytes(file_size_);
  if (file_ == nullptr) {
    std::fclose(f);
    return fail("out of memory for the file", "");
  }
  const std::size_t n = std::fread(file_, 1, file_size_, f);
  std::fclose(f);
  if (n != file_size_) return fail("short read", "");
  const std::span<const std::byte> bytes(file_, file_size_);
  const auto pre = nn::format::peek_preset(bytes);
  if (!pre) return fail("not a model", pre.error().what());
  preset_ = *pre;
  const auto view = nn::format::decode(bytes, *preset_, nn::format::ModelKind::int8);
  if (!view) return fail("refused", view.error().what());
  view_ = *view;
  arena_size_ = nn::Int8Engine::arena_bytes(*preset_);
  arena_ = aligned_bytes(arena_size_);
  if (arena_ == nullptr) return fail("out of memory for the arena", "");
  const auto prep = engine_.prepare(view_, std::span<std::byte>(arena_, arena_size_));
  if (!prep) return fail("engine refused it", prep.error().what());
  return true;
}

bool parse_camera(const char* spec, CameraSpec& out) {
  constexpr std::string_view kV4l2 = "v4l2:";
  constexpr std::string_view kSlot = "slot:";
  const std::string_view s = spec;
  if (s.size() > kV4l2.size() && s.substr(0, kV4l2.size()) == kV4l2) {
    out = {CameraKind::kV4l2, spec + kV4l2.size()};
    return true;
  }
  if (s.size() > kSlot.size() && s.substr(0, kSlot.size()) == kSlot) {
    out = {CameraKind::kSlot, spec + kSlot.size()};
    return true;
  }
  return false;
}

}  // namespace canopy::boards::linux_aarch64
