// sitl/camera_link: the camera frames of a SITL flight in POSIX shared memory
// (/dev/shm/canopy-cam-NAME), written by canopy-sim (--camera) and read by the firmware side as
// a hal::Camera. A ring of the last kFrames frames, each with its capture and its publication
// time (simulated us), so a reader picks "the newest frame published at or before now" and the
// frame a firmware step sees is a function of simulated time, not of how the processes were
// scheduled. Single writer; readers never block it. Owns the mapping only; never allocates after
// open(), never waits (bounded retries).
//
// Layout (version 2): a 64-byte slot header (magic, version, capacity per frame, header size,
// frame count, frames written so far), kFrames 64-byte entry headers (seqlock counter, width,
// height, byte count, sequence number, capture time, publication time), then kFrames pixel
// areas of capacity_bytes each (BGR, HWC, top row first). Frame with sequence number s (first
// frame: 1) lives in entry (s - 1) % kFrames.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/hal/hal.hpp"

namespace canopy::sitl::camera_link {

inline constexpr uint32_t kMagic = 0x4D414343u;   // "CCAM" little-endian
inline constexpr uint32_t kVersion = 2;           // 1: one frame, no publication time
inline constexpr uint32_t kFrames = 4;            // frames kept (see FrameReader::grab_at)
inline constexpr std::size_t kMaxNameChars = 64;
inline constexpr uint32_t kMaxSide = 4096;        // pixels
inline constexpr int kReadRetries = 8;            // seqlock retries before "no data this time"
inline constexpr uint64_t kNewest = UINT64_MAX;   // grab_at(): any publication time

// One frame's header. Every field the writer changes is an atomic so concurrent reads are
// defined; `lock` is odd while the entry is being (re)written.
struct FrameEntry {
  std::atomic<uint32_t> lock;          // seqlock counter of this entry
  std::atomic<uint32_t> width;
  std::atomic<uint32_t> height;
  std::atomic<uint32_t> bytes;         // width * height * 3
  std::atomic<uint64_t> sequence;      // 0: empty
  std::atomic<uint64_t> capture_us;    // sim time the frame shows
  std::atomic<uint64_t> publish_us;    // sim time from which a reader may see it
};
inline constexpr std::size_t kEntryBytes = 64;
static_assert(sizeof(FrameEntry) <= kEntryBytes);

// The shared slot header, entries after it. `written` is stored (release) after the entry of
// frame `written` is complete.
struct SlotHeader {
  uint32_t magic;
  uint32_t version;
  uint32_t capacity_bytes;             // room for one frame's pixels
  uint32_t header_bytes;               // offset of the first pixel area
  uint32_t frames;                     // kFrames
  uint32_t reserved;
  std::atomic<uint64_t> written;       // frames published so far
};
static_assert(std::atomic<uint32_t>::is_always_lock_free && std::atomic<uint64_t>::is_always_lock_free,
              "the seqlock headers live in shared memory: their atomics must be lock-free");
inline constexpr std::size_t kSlotHeaderBytes = 64;
static_assert(sizeof(SlotHeader) <= kSlotHeaderBytes);
inline constexpr std::size_t kHeaderBytes = kSlotHeaderBytes + kFrames * kEntryBytes;

enum class LinkError : uint8_t {
  kNone,
  kBadName,       // empty, longer than kMaxNameChars, or not [A-Za-z0-9_.-]
  kBadSize,       // zero or larger than kMaxSide per side
  kOpen,          // shm_open failed (reader: no such slot yet)
  kResize,        // ftruncate failed
  kMap,           // mmap failed
  kBadHeader,     // magic / sizes do not match
  kBadVersion,    // a slot of another layout version (writer and reader from different builds)
  kTooLarge,      // write(): frame larger than the slot
  kBadTime,       // write(): publication before capture or before the previous publication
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
  // Publishes one frame (bgr: width*height*3 bytes) captured at capture_us, visible to readers
  // asking for a time >= publish_us. Publication times never decrease and are >= capture_us
  // (kBadTime otherwise, nothing written). Overwrites the frame kFrames back. Readers see a
  // frame whole or not at all. Call it before the simulator sends the RawIMU of publish_us.
  LinkError write(uint64_t capture_us, uint64_t publish_us, uint32_t width, uint32_t height,
                  std::span<const uint8_t> bgr);
  uint64_t frames_written() const { return written_; }
  // Removes the slot's name (the writer stays mapped until destroyed).
  void unlink();

 private:
  void close();
  SlotHeader* header_ = nullptr;
  FrameEntry* entries_ = nullptr;
  uint8_t* pixels_ = nullptr;
  std::size_t map_bytes_ = 0;
  uint64_t written_ = 0;
  uint64_t last_publish_us_ = 0;
  char path_[kMaxNameChars + 16] = {};
};

// hal::Camera over a slot.
// grab_at(now_us): the newest frame whose publication time is <= now_us. kNew when that frame
// was not returned before, kNoData when it was, when none is published by now_us, or when the
// writer was mid-write kReadRetries times in a row; kFault when not open. The answer depends
// only on the frames written and now_us as long as the writer is fewer than kFrames - 1 frames
// ahead of now_us (it then never touches the frame picked): the lockstep guarantees that.
// grab(): grab_at(kNewest), the newest frame published (tools and tests; the firmware's SITL
// camera asks with its step time).
class FrameReader final : public hal::Camera {
 public:
  FrameReader() = default;
  ~FrameReader() override;
  FrameReader(const FrameReader&) = delete;
  FrameReader& operator=(const FrameReader&) = delete;
  // Maps an existing slot read-only and allocates the private frame copy (init only).
  // kBadVersion names a slot of another layout version (found_version() says which).
  LinkError open(const char* name);
  bool is_open() const { return header_ != nullptr; }
  hal::ReadStatus grab_at(uint64_t now_us, hal::CameraFrame& out);
  hal::ReadStatus grab(hal::CameraFrame& out) override { return grab_at(kNewest, out); }
  uint64_t last_sequence() const { return last_seq_; }
  uint64_t last_publish_us() const { return last_publish_us_; }
  uint32_t found_version() const { return found_version_; }
  uint64_t torn_reads() const { return torn_; }   // seqlock retries (entry rewritten while read)
  // grab_at() calls that found kFrames frames all published after now_us: the frame they
  // should have returned was already overwritten (writer too far ahead).
  uint64_t overrun_reads() const { return overrun_; }

 private:
  void close();
  const SlotHeader* header_ = nullptr;
  const FrameEntry* entries_ = nullptr;
  const uint8_t* pixels_ = nullptr;
  std::size_t map_bytes_ = 0;
  uint32_t capacity_ = 0;
  uint8_t* copy_ = nullptr;          // capacity bytes, owned (allocated in open())
  uint64_t last_seq_ = 0;
  uint64_t last_publish_us_ = 0;
  uint32_t found_version_ = 0;
  uint64_t torn_ = 0;
  uint64_t overrun_ = 0;
};

}  // namespace canopy::sitl::camera_link
