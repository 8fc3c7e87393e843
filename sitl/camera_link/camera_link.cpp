// sitl/camera_link: the shared-memory frame slot (see camera_link.hpp).
#include "sitl/camera_link/camera_link.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <new>

namespace canopy::sitl::camera_link {
namespace {

constexpr char kPrefix[] = "/canopy-cam-";
constexpr uint32_t kBytesPerPixel = 3;

bool name_char_ok(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-' ||
         c == '.';
}

}  // namespace

const char* link_error_name(LinkError e) {
  switch (e) {
    case LinkError::kNone: return "ok";
    case LinkError::kBadName: return "bad slot name (1..64 of A-Z a-z 0-9 _ . -)";
    case LinkError::kBadSize: return "bad frame size (1..4096 pixels per side)";
    case LinkError::kOpen: return "cannot open the shared-memory slot";
    case LinkError::kResize: return "cannot size the shared-memory slot";
    case LinkError::kMap: return "cannot map the shared-memory slot";
    case LinkError::kBadHeader: return "slot header does not match (magic, version or size)";
    case LinkError::kTooLarge: return "frame larger than the slot or buffer size wrong";
    case LinkError::kNotOpen: return "slot not open";
  }
  return "unknown";
}

bool slot_path(const char* name, char (&out)[kMaxNameChars + 16]) {
  if (name == nullptr) return false;
  const std::size_t n = std::strlen(name);
  if (n == 0 || n > kMaxNameChars) return false;
  for (std::size_t i = 0; i < n; ++i)
    if (!name_char_ok(name[i])) return false;
  if (name[0] == '.') return false;
  std::memcpy(out, kPrefix, sizeof kPrefix - 1);
  std::memcpy(out + sizeof kPrefix - 1, name, n + 1);
  return true;
}

// ---- writer ---------------------------------------------------------------------------------
FrameWriter::~FrameWriter() { close(); }

void FrameWriter::close() {
  if (header_ != nullptr) ::munmap(header_, map_bytes_);
  header_ = nullptr;
  pixels_ = nullptr;
  map_bytes_ = 0;
}

void FrameWriter::unlink() {
  if (path_[0] != '\0') ::shm_unlink(path_);
}

LinkError FrameWriter::open(const char* name, uint32_t max_width, uint32_t max_height) {
  close();
  if (!slot_path(name, path_)) {
    path_[0] = '\0';
    return LinkError::kBadName;
  }
  if (max_width == 0 || max_height == 0 || max_width > kMaxSide || max_height > kMaxSide) return LinkError::kBadSize;
  const uint32_t capacity = max_width * max_height * kBytesPerPixel;
  // A fresh object each time: a reader still mapping an old slot keeps its own copy.
  ::shm_unlink(path_);
  const int fd = ::shm_open(path_, O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (fd < 0) return LinkError::kOpen;
  const std::size_t bytes = kHeaderBytes + capacity;
  if (::ftruncate(fd, static_cast<off_t>(bytes)) != 0) {
    ::close(fd);
    return LinkError::kResize;
  }
  void* m = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) return LinkError::kMap;
  map_bytes_ = bytes;
  header_ = new (m) SlotHeader{};
  pixels_ = static_cast<uint8_t*>(m) + kHeaderBytes;
  header_->version = kVersion;
  header_->capacity_bytes = capacity;
  header_->header_bytes = static_cast<uint32_t>(kHeaderBytes);
  written_ = 0;
  std::atomic_thread_fence(std::memory_order_release);
  __atomic_store_n(&header_->magic, kMagic, __ATOMIC_RELEASE);   // last: the slot is ready
  return LinkError::kNone;
}

LinkError FrameWriter::write(uint64_t timestamp_us, uint32_t width, uint32_t height,
                             std::span<const uint8_t> bgr) {
  if (header_ == nullptr) return LinkError::kNotOpen;
  if (width == 0 || height == 0 || width > kMaxSide || height > kMaxSide) return LinkError::kBadSize;
  const std::size_t bytes = static_cast<std::size_t>(width) * height * kBytesPerPixel;
  if (bytes > header_->capacity_bytes || bgr.size() != bytes) return LinkError::kTooLarge;
  const uint32_t s = header_->lock.load(std::memory_order_relaxed);
  header_->lock.store(s + 1, std::memory_order_relaxed);   // odd: writing
  std::atomic_thread_fence(std::memory_order_release);
  header_->width.store(width, std::memory_order_relaxed);
  header_->height.store(height, std::memory_order_relaxed);
  header_->bytes.store(static_cast<uint32_t>(bytes), std::memory_order_relaxed);
  header_->timestamp_us.store(timestamp_us, std::memory_order_relaxed);
  header_->sequence.store(written_ + 1, std::memory_order_relaxed);
  std::memcpy(pixels_, bgr.data(), bytes);
  header_->lock.store(s + 2, std::memory_order_release);   // even: consistent
  ++written_;
  return LinkError::kNone;
}

// ---- reader ---------------------------------------------------------------------------------
FrameReader::~FrameReader() { close(); }

void FrameReader::close() {
  if (header_ != nullptr) ::munmap(const_cast<SlotHeader*>(header_), map_bytes_);
  header_ = nullptr;
  pixels_ = nullptr;
  map_bytes_ = 0;
  delete[] copy_;
  copy_ = nullptr;
}

LinkError FrameReader::open(const char* name) {
  close();
  char path[kMaxNameChars + 16];
  if (!slot_path(name, path)) return LinkError::kBadName;
  const int fd = ::shm_open(path, O_RDONLY | O_CLOEXEC, 0);
  if (fd < 0) return LinkError::kOpen;
  struct stat st {};
  if (::fstat(fd, &st) != 0 || st.st_size < static_cast<off_t>(kHeaderBytes)) {
    ::close(fd);
    return LinkError::kBadHeader;
  }
  const auto bytes = static_cast<std::size_t>(st.st_size);
  void* m = ::mmap(nullptr, bytes, PROT_READ, MAP_SHARED, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) return LinkError::kMap;
  const auto* h = static_cast<const SlotHeader*>(m);
  const uint32_t magic = __atomic_load_n(&h->magic, __ATOMIC_ACQUIRE);
  if (magic != kMagic || h->version != kVersion || h->header_bytes != kHeaderBytes ||
      kHeaderBytes + h->capacity_bytes != bytes) {
    ::munmap(m, bytes);
    return LinkError::kBadHeader;
  }
  copy_ = new (std::nothrow) uint8_t[h->capacity_bytes];
  if (copy_ == nullptr) {
    ::munmap(m, bytes);
    return LinkError::kMap;
  }
  header_ = h;
  pixels_ = static_cast<const uint8_t*>(m) + kHeaderBytes;
  map_bytes_ = bytes;
  last_seq_ = 0;
  return LinkError::kNone;
}

hal::ReadStatus FrameReader::grab(hal::CameraFrame& out) {
  if (header_ == nullptr) return hal::ReadStatus::kFault;
  for (int attempt = 0; attempt < kReadRetries; ++attempt) {
    const uint32_t s1 = header_->lock.load(std::memory_order_acquire);
    if (s1 & 1u) {
      ++torn_;
      continue;
    }
    const uint64_t seq = header_->sequence.load(std::memory_order_relaxed);
    if (seq == last_seq_) return hal::ReadStatus::kNoData;
    const uint32_t w = header_->width.load(std::memory_order_relaxed);
    const uint32_t h = header_->height.load(std::memory_order_relaxed);
    const uint32_t n = header_->bytes.load(std::memory_order_relaxed);
    const uint64_t t = header_->timestamp_us.load(std::memory_order_relaxed);
    if (n > header_->capacity_bytes || static_cast<uint64_t>(w) * h * kBytesPerPixel != n || w > kMaxSide ||
        h > kMaxSide) {
      ++torn_;   // a header caught mid-update; the lock check below would reject it anyway
      continue;
    }
    std::memcpy(copy_, pixels_, n);
    std::atomic_thread_fence(std::memory_order_acquire);
    if (header_->lock.load(std::memory_order_relaxed) != s1) {
      ++torn_;
      continue;
    }
    last_seq_ = seq;
    out.timestamp_us = t;
    out.width = static_cast<uint16_t>(w);
    out.height = static_cast<uint16_t>(h);
    out.bgr = copy_;
    return hal::ReadStatus::kNew;
  }
  return hal::ReadStatus::kNoData;
}

}  // namespace canopy::sitl::camera_link
