// sitl/camera_link: one camera frame slot in POSIX shared memory (/dev/shm/canopy-cam-NAME),
// written by canopy-sim (--camera) and read by the firmware side as a hal::Camera. Layout: a
// fixed header (magic, version, capacity, seqlock counter, frame sequence number, timestamp,
// width, height, byte count) followed by the BGR bytes. Single writer; readers never block it.
// Owns the mapping only; never allocates after open(), never waits (bounded retries).
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/hal/hal.hpp"

namespace canopy::sitl::camera_link {

inline constexpr uint32_t kMagic = 0x4D414343u;   // "CCAM" little-endian
inline constexpr uint32_t kVersion = 1;
inline constexpr std::size_t kMaxNameChars = 64;
inline constexpr uint32_t kMaxSide = 4096;       // pixels
inline constexpr int kReadRetries = 8;           // seqlock retries before "no data this time"

// The shared header. Every field the writer changes after creation is an atomic so concurrent
// reads are defined; `lock` is odd while a frame is being written.
struct SlotHeader {
  uint32_t magic;
  uint32_t version;
  uint32_t capacity_bytes;           // room for pixels after the header
  uint32_t header_bytes;             // offset of the pixels
  std::atomic<uint32_t> lock;        // seqlock counter
  std::atomic<uint32_t> width;
  std::atomic<uint32_t> height;
  std::atomic<uint32_t> bytes;       // width * height * 3
  std::atomic<uint64_t> sequence;    // frames written so far (first frame: 1)
  std::atomic<uint64_t> timestamp_us;// sim time of the frame
};
static_assert(std::atomic<uint32_t>::is_always_lock_free && std::atomic<uint64_t>::is_always_lock_free,
              "the seqlock header lives in shared memory: its atomics must be lock-free");
inline constexpr std::size_t kHeaderBytes = 64;
static_assert(sizeof(SlotHeader) <= kHeaderBytes);

enum class LinkError : uint8_t {
  kNone,
  kBadName,       // empty, longer than kMaxNameChars, or not [A-Za-z0-9_.-]
  kBadSize,       // zero or larger than kMaxSide per side
  kOpen,          // shm_open failed (reader: no such slot yet)
  kResize,        // ftruncate failed
  kMap,           // mmap failed
  kBadHeader,     // magic / version / sizes do not match
  kTooLarge,      // write(): frame larger than the slot
  kNotOpen,
};
const char* link_error_name(LinkError e);

// "/canopy-cam-NAME" (the shm_open name; the file is /dev/shm/canopy-cam-NAME).
bool slot_path(const char* name, char (&out)[kMaxNameChars + 16]);

class FrameWriter {
 public:
  FrameWriter() = default;
  ~FrameWriter();
  FrameWriter(const FrameWriter&) = delete;
  FrameWriter& operator=(const FrameWriter&) = delete;
  // Creates (or re-creates) the slot with room for max_width x max_height BGR frames.
  LinkError open(const char* name, uint32_t max_width, uint32_t max_height);
  // Publishes one frame (bgr: width*height*3 bytes). Readers see it whole or not at all.
  LinkError write(uint64_t timestamp_us, uint32_t width, uint32_t height, std::span<const uint8_t> bgr);
  uint64_t frames_written() const { return written_; }
  // Removes the slot's name (the writer stays mapped until destroyed).
  void unlink();

 private:
  void close();
  SlotHeader* header_ = nullptr;
  uint8_t* pixels_ = nullptr;
  std::size_t map_bytes_ = 0;
  uint64_t written_ = 0;
  char path_[kMaxNameChars + 16] = {};
};

// hal::Camera over a slot. grab(): kNew for a frame not seen before, kNoData when the writer
// has published nothing new (or is mid-write kReadRetries times in a row), kFault when closed.
class FrameReader final : public hal::Camera {
 public:
  FrameReader() = default;
  ~FrameReader() override;
  FrameReader(const FrameReader&) = delete;
  FrameReader& operator=(const FrameReader&) = delete;
  // Maps an existing slot read-only and allocates the private frame copy (init only).
  LinkError open(const char* name);
  hal::ReadStatus grab(hal::CameraFrame& out) override;
  uint64_t last_sequence() const { return last_seq_; }
  uint64_t torn_reads() const { return torn_; }

 private:
  void close();
  const SlotHeader* header_ = nullptr;
  const uint8_t* pixels_ = nullptr;
  std::size_t map_bytes_ = 0;
  uint8_t* copy_ = nullptr;          // capacity_bytes, owned (allocated in open())
  uint64_t last_seq_ = 0;
  uint64_t torn_ = 0;
};

}  // namespace canopy::sitl::camera_link
