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
    case LinkError::kBadHeader: return "slot header does not match (magic, frame count or size)";
    case LinkError::kBadVersion:
      return "slot layout version differs from this reader's (canopy-sim and canopy-fw from different builds?)";
    case LinkError::kTooLarge: return "frame larger than the slot or buffer size wrong";
    case LinkError::kBadTime: return "frame published before its capture or before the previous frame";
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
  entries_ = nullptr;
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
  const std::size_t bytes = kHeaderBytes + static_cast<std::size_t>(kFrames) * capacity;
  if (::ftruncate(fd, static_cast<off_t>(bytes)) != 0) {
    ::close(fd);
    return LinkError::kResize;
  }
  void* m = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) return LinkError::kMap;
  map_bytes_ = bytes;
  auto* base = static_cast<uint8_t*>(m);
  header_ = new (m) SlotHeader{};
  entries_ = reinterpret_cast<FrameEntry*>(base + kSlotHeaderBytes);
  for (uint32_t i = 0; i < kFrames; ++i) new (base + kSlotHeaderBytes + i * kEntryBytes) FrameEntry{};
  pixels_ = base + kHeaderBytes;
  header_->version = kVersion;
  header_->capacity_bytes = capacity;
  header_->header_bytes = static_cast<uint32_t>(kHeaderBytes);
  header_->frames = kFrames;
  written_ = 0;
  last_publish_us_ = 0;
  std::atomic_thread_fence(std::memory_order_release);
  __atomic_store_n(&header_->magic, kMagic, __ATOMIC_RELEASE);   // last: the slot is ready
  return LinkError::kNone;
}

LinkError FrameWriter::write(uint64_t capture_us, uint64_t publish_us, uint32_t width, uint32_t height,
                             std::span<const uint8_t> bgr) {
  if (header_ == nullptr) return LinkError::kNotOpen;
  if (width == 0 || height == 0 || width > kMaxSide || height > kMaxSide) return LinkError::kBadSize;
  const std::size_t bytes = static_cast<std::size_t>(width) * height * kBytesPerPixel;
  if (bytes > header_->capacity_bytes || bgr.size() != bytes) return LinkError::kTooLarge;
  if (publish_us < capture_us || (written_ > 0 && publish_us < last_publish_us_)) return LinkError::kBadTime;
  const uint64_t seq = written_ + 1;
  const auto index = static_cast<std::size_t>((seq - 1) % kFrames);
  FrameEntry& e = entries_[index];
  const uint32_t s = e.lock.load(std::memory_order_relaxed);
  e.lock.store(s + 1, std::memory_order_relaxed);   // odd: rewriting this entry
  std::atomic_thread_fence(std::memory_order_release);
  e.width.store(width, std::memory_order_relaxed);
  e.height.store(height, std::memory_order_relaxed);
  e.bytes.store(static_cast<uint32_t>(bytes), std::memory_order_relaxed);
  e.sequence.store(seq, std::memory_order_relaxed);
  e.capture_us.store(capture_us, std::memory_order_relaxed);
  e.publish_us.store(publish_us, std::memory_order_relaxed);
  std::memcpy(pixels_ + index * header_->capacity_bytes, bgr.data(), bytes);
  e.lock.store(s + 2, std::memory_order_release);    // even: consistent
  header_->written.store(seq, std::memory_order_release);
  written_ = seq;
  last_publish_us_ = publish_us;
  return LinkError::kNone;
}

// ---- reader ---------------------------------------------------------------------------------
FrameReader::~FrameReader() { close(); }

void FrameReader::close() {
  if (header_ != nullptr) ::munmap(const_cast<SlotHeader*>(header_), map_bytes_);
  header_ = nullptr;
  entries_ = nullptr;
  pixels_ = nullptr;
  map_bytes_ = 0;
  capacity_ = 0;
  delete[] copy_;
  copy_ = nullptr;
}

LinkError FrameReader::open(const char* name) {
  close();
  found_version_ = 0;
  char path[kMaxNameChars + 16];
  if (!slot_path(name, path)) return LinkError::kBadName;
  const int fd = ::shm_open(path, O_RDONLY | O_CLOEXEC, 0);
  if (fd < 0) return LinkError::kOpen;
  struct stat st {};
  // Every layout version starts with magic and version: those two are read before the sizes.
  if (::fstat(fd, &st) != 0 || st.st_size < static_cast<off_t>(2 * sizeof(uint32_t))) {
    ::close(fd);
    return LinkError::kBadHeader;
  }
  const auto bytes = static_cast<std::size_t>(st.st_size);
  void* m = ::mmap(nullptr, bytes, PROT_READ, MAP_SHARED, fd, 0);
  ::close(fd);
  if (m == MAP_FAILED) return LinkError::kMap;
  const auto* h = static_cast<const SlotHeader*>(m);
  const uint32_t magic = __atomic_load_n(&h->magic, __ATOMIC_ACQUIRE);
  if (magic != kMagic) {
    ::munmap(m, bytes);
    return LinkError::kBadHeader;
  }
  found_version_ = h->version;
  if (h->version != kVersion) {
    ::munmap(m, bytes);
    return LinkError::kBadVersion;
  }
  if (bytes < kHeaderBytes || h->header_bytes != kHeaderBytes || h->frames != kFrames || h->capacity_bytes == 0 ||
      kHeaderBytes + static_cast<std::size_t>(kFrames) * h->capacity_bytes != bytes) {
    ::munmap(m, bytes);
    return LinkError::kBadHeader;
  }
  copy_ = new (std::nothrow) uint8_t[h->capacity_bytes];
  if (copy_ == nullptr) {
    ::munmap(m, bytes);
    return LinkError::kMap;
  }
  header_ = h;
  entries_ = reinterpret_cast<const FrameEntry*>(static_cast<const uint8_t*>(m) + kSlotHeaderBytes);
  pixels_ = static_cast<const uint8_t*>(m) + kHeaderBytes;
  map_bytes_ = bytes;
  capacity_ = h->capacity_bytes;
  last_seq_ = 0;
  last_publish_us_ = 0;
  return LinkError::kNone;
}

// Frames are published in sequence order with non-decreasing publication times, so the newest
// eligible frame is found scanning from the newest sequence number down. An entry found odd,
// changed or holding another sequence number than expected was rewritten by the writer
// (lapped): the scan restarts from the new `written` (a torn read, counted). Under the lockstep
// the writer is at most a frame or two ahead, so only the oldest entry can be rewritten while a
// step reads and the frame picked is never touched: the retries cannot change which frame (or
// which bytes) a step gets.
hal::ReadStatus FrameReader::grab_at(uint64_t now_us, hal::CameraFrame& out) {
  if (header_ == nullptr) return hal::ReadStatus::kFault;
  for (int attempt = 0; attempt < kReadRetries; ++attempt) {
    const uint64_t n = header_->written.load(std::memory_order_acquire);
    if (n == 0) return hal::ReadStatus::kNoData;
    const uint64_t lo = n > kFrames ? n - kFrames + 1 : 1;
    uint64_t pick = 0;
    uint32_t pick_lock = 0;
    bool lapped = false;
    for (uint64_t seq = n; seq >= lo; --seq) {
      const FrameEntry& e = entries_[(seq - 1) % kFrames];
      const uint32_t s1 = e.lock.load(std::memory_order_acquire);
      const uint64_t es = e.sequence.load(std::memory_order_relaxed);
      const uint64_t pub = e.publish_us.load(std::memory_order_relaxed);
      std::atomic_thread_fence(std::memory_order_acquire);
      if ((s1 & 1u) != 0 || e.lock.load(std::memory_order_relaxed) != s1 || es != seq) {
        lapped = true;
        break;
      }
      if (pub <= now_us) {
        pick = seq;
        pick_lock = s1;
        break;
      }
    }
    if (lapped) {
      ++torn_;
      continue;
    }
    if (pick == 0) {
      if (lo > 1) ++overrun_;   // kFrames frames all after now: the one wanted is gone
      return hal::ReadStatus::kNoData;
    }
    if (pick <= last_seq_) return hal::ReadStatus::kNoData;   // seen (or now went backwards)
    const std::size_t index = static_cast<std::size_t>((pick - 1) % kFrames);
    const FrameEntry& e = entries_[index];
    const uint32_t w = e.width.load(std::memory_order_relaxed);
    const uint32_t h = e.height.load(std::memory_order_relaxed);
    const uint32_t nb = e.bytes.load(std::memory_order_relaxed);
    const uint64_t cap = e.capture_us.load(std::memory_order_relaxed);
    const uint64_t pub = e.publish_us.load(std::memory_order_relaxed);
    if (nb > capacity_ || static_cast<uint64_t>(w) * h * kBytesPerPixel != nb || w > kMaxSide || h > kMaxSide) {
      ++torn_;   // a header caught mid-update; the lock check below would reject it anyway
      continue;
    }
    std::memcpy(copy_, pixels_ + index * capacity_, nb);
    std::atomic_thread_fence(std::memory_order_acquire);
    if (e.lock.load(std::memory_order_relaxed) != pick_lock) {
      ++torn_;
      continue;
    }
    last_seq_ = pick;
    last_publish_us_ = pub;
    out.timestamp_us = cap;
    out.width = static_cast<uint16_t>(w);
    out.height = static_cast<uint16_t>(h);
    out.bgr = copy_;
    return hal::ReadStatus::kNew;
  }
  return hal::ReadStatus::kNoData;
}

}  // namespace canopy::sitl::camera_link
