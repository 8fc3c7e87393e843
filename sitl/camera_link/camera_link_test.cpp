// sitl/camera_link: a frame written by one object is read whole by another; seqlock under a
// concurrent writer never yields a torn frame; the lockstep selection (newest frame published at
// or before the reader's time) and the layout checks.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <string>
#include <thread>
#include <vector>

#include "sitl/camera_link/camera_link.hpp"

namespace canopy::sitl::camera_link {
namespace {

std::string unique_name(const char* tag) { return std::string("test-") + tag + "-" + std::to_string(::getpid()); }

TEST(CameraLink, FrameWrittenByOneObjectIsReadByAnother) {
  const std::string name = unique_name("rw");
  FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), 8, 4), LinkError::kNone);
  FrameReader r;
  ASSERT_EQ(r.open(name.c_str()), LinkError::kNone);
  hal::CameraFrame f;
  EXPECT_EQ(r.grab(f), hal::ReadStatus::kNoData);   // nothing written yet
  std::vector<uint8_t> bgr(6 * 4 * 3);
  for (std::size_t i = 0; i < bgr.size(); ++i) bgr[i] = static_cast<uint8_t>(i * 7 + 3);
  ASSERT_EQ(w.write(123456, 123456, 6, 4, bgr), LinkError::kNone);
  ASSERT_EQ(r.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.timestamp_us, 123456u);
  EXPECT_EQ(f.width, 6);
  EXPECT_EQ(f.height, 4);
  ASSERT_NE(f.bgr, nullptr);
  EXPECT_EQ(std::vector<uint8_t>(f.bgr, f.bgr + bgr.size()), bgr);
  EXPECT_EQ(r.last_sequence(), 1u);
  EXPECT_EQ(r.grab(f), hal::ReadStatus::kNoData);   // same frame again is not new
  bgr[0] = 99;
  ASSERT_EQ(w.write(223456, 223456, 6, 4, bgr), LinkError::kNone);
  ASSERT_EQ(r.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.timestamp_us, 223456u);
  EXPECT_EQ(f.bgr[0], 99);
  EXPECT_EQ(r.last_sequence(), 2u);
  w.unlink();
}

TEST(CameraLink, BadInputIsRefusedWithANamedError) {
  FrameWriter w;
  EXPECT_EQ(w.open("", 8, 8), LinkError::kBadName);
  EXPECT_EQ(w.open("a/b", 8, 8), LinkError::kBadName);
  EXPECT_EQ(w.open(std::string(65, 'a').c_str(), 8, 8), LinkError::kBadName);
  const std::string name = unique_name("bad");
  EXPECT_EQ(w.open(name.c_str(), 0, 8), LinkError::kBadSize);
  std::vector<uint8_t> small(4 * 4 * 3);
  EXPECT_EQ(w.write(0, 0, 4, 4, small), LinkError::kNotOpen);
  ASSERT_EQ(w.open(name.c_str(), 4, 4), LinkError::kNone);
  std::vector<uint8_t> big(5 * 5 * 3);
  EXPECT_EQ(w.write(0, 0, 5, 5, big), LinkError::kTooLarge);
  EXPECT_EQ(w.write(0, 0, 4, 4, big), LinkError::kTooLarge);   // buffer size does not match
  w.unlink();
  FrameReader r;
  EXPECT_EQ(r.open(unique_name("absent").c_str()), LinkError::kOpen);
  hal::CameraFrame f;
  EXPECT_EQ(r.grab(f), hal::ReadStatus::kFault);
  EXPECT_STRNE(link_error_name(LinkError::kOpen), link_error_name(LinkError::kNone));
}

TEST(CameraLink, ConcurrentWriterNeverYieldsATornFrame) {
  const std::string name = unique_name("race");
  constexpr uint32_t kW = 32, kH = 24;
  FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), kW, kH), LinkError::kNone);
  FrameReader r;
  ASSERT_EQ(r.open(name.c_str()), LinkError::kNone);
  constexpr uint64_t kFrames = 5000;
  std::atomic<bool> done{false};
  std::thread writer([&] {
    std::vector<uint8_t> bgr(kW * kH * 3);
    for (uint64_t k = 1; k <= kFrames; ++k) {
      std::fill(bgr.begin(), bgr.end(), static_cast<uint8_t>(k & 0xFF));
      w.write(k, k, kW, kH, bgr);   // timestamp k, every byte k mod 256
    }
    done = true;
  });
  int frames = 0, bad = 0;
  uint64_t last_t = 0;
  auto check = [&](const hal::CameraFrame& f) {
    ++frames;
    if (f.timestamp_us <= last_t) ++bad;
    last_t = f.timestamp_us;
    const auto want = static_cast<uint8_t>(f.timestamp_us & 0xFF);
    for (uint32_t b = 0; b < kW * kH * 3; ++b)
      if (f.bgr[b] != want) {
        ++bad;
        break;
      }
  };
  hal::CameraFrame f;
  for (int i = 0; i < 50'000'000 && !done; ++i)
    if (r.grab(f) == hal::ReadStatus::kNew) check(f);
  writer.join();
  // After the writer stopped the last frame is there, whole (or was already read).
  if (r.grab(f) == hal::ReadStatus::kNew) check(f);
  EXPECT_EQ(last_t, kFrames);
  EXPECT_GT(frames, 0);
  EXPECT_EQ(bad, 0) << frames << " frames read, " << r.torn_reads() << " torn reads retried";
  w.unlink();
}

// ---- lockstep selection ----------------------------------------------------------------------
// A frame of `side` x `side` pixels, every byte `v`.
std::vector<uint8_t> flat(uint32_t side, uint8_t v) { return std::vector<uint8_t>(side * side * 3, v); }

struct Slot {
  explicit Slot(const char* tag, uint32_t side = 4) : name(unique_name(tag)), side_(side) {
    EXPECT_EQ(w.open(name.c_str(), side, side), LinkError::kNone);
    EXPECT_EQ(r.open(name.c_str()), LinkError::kNone);
  }
  ~Slot() { w.unlink(); }
  // Frame `v`: captured at v * 10 - 5, published at pub_us, every byte v.
  LinkError put(uint8_t v, uint64_t pub_us) {
    const std::vector<uint8_t> bgr = flat(side_, v);
    return w.write(static_cast<uint64_t>(v) * 10 - 5, pub_us, side_, side_, bgr);
  }
  std::string name;
  uint32_t side_;
  FrameWriter w;
  FrameReader r;
  hal::CameraFrame f;
};

TEST(CameraLinkLockstep, FrameIsNotSeenBeforeItsPublicationTime) {
  Slot s("early");
  ASSERT_EQ(s.put(1, 120), LinkError::kNone);
  EXPECT_EQ(s.r.grab_at(0, s.f), hal::ReadStatus::kNoData);
  EXPECT_EQ(s.r.grab_at(119, s.f), hal::ReadStatus::kNoData);
  ASSERT_EQ(s.r.grab_at(120, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.timestamp_us, 5u);   // the capture time, not the publication time
  EXPECT_EQ(s.f.bgr[0], 1);
  EXPECT_EQ(s.r.last_publish_us(), 120u);
  EXPECT_EQ(s.r.grab_at(500, s.f), hal::ReadStatus::kNoData);   // the same frame is not new
}

TEST(CameraLinkLockstep, NewestEligibleFrameIsReturnedNotTheNewestWritten) {
  Slot s("newest");
  ASSERT_EQ(s.put(1, 100), LinkError::kNone);
  ASSERT_EQ(s.put(2, 200), LinkError::kNone);
  ASSERT_EQ(s.put(3, 300), LinkError::kNone);   // already written for a later step
  ASSERT_EQ(s.r.grab_at(250, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.bgr[0], 2);
  EXPECT_EQ(s.f.timestamp_us, 15u);
  EXPECT_EQ(s.r.last_sequence(), 2u);
  EXPECT_EQ(s.r.grab_at(299, s.f), hal::ReadStatus::kNoData);   // frame 3 is still in the future
  ASSERT_EQ(s.r.grab_at(300, s.f), hal::ReadStatus::kNew);      // published exactly now: seen
  EXPECT_EQ(s.f.bgr[0], 3);
  EXPECT_EQ(s.r.overrun_reads(), 0u);
  EXPECT_EQ(s.r.torn_reads(), 0u);
}

TEST(CameraLinkLockstep, AReaderThatFellBehindSkipsToTheNewestEligibleFrame) {
  Slot s("skip");
  for (uint8_t v = 1; v <= 3; ++v) ASSERT_EQ(s.put(v, v * 100u), LinkError::kNone);
  ASSERT_EQ(s.r.grab_at(350, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.bgr[0], 3);   // frames 1 and 2 skipped, as a real camera drops frames
}

TEST(CameraLinkLockstep, FramesPublishedAtTheSameTimeGiveTheLaterOne) {
  Slot s("same");
  ASSERT_EQ(s.put(1, 100), LinkError::kNone);
  ASSERT_EQ(s.put(2, 100), LinkError::kNone);
  ASSERT_EQ(s.r.grab_at(100, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.bgr[0], 2);
}

TEST(CameraLinkLockstep, RingWrapKeepsTheLastFramesWithTheirBytes) {
  Slot s("wrap");
  constexpr uint8_t kWritten = 3 * kFrames + 1;   // the ring wrapped three times
  for (uint8_t v = 1; v <= kWritten; ++v) ASSERT_EQ(s.put(v, v * 100u), LinkError::kNone);
  EXPECT_EQ(s.w.frames_written(), kWritten);
  // The oldest frame still kept, then one in the middle, then the newest.
  const uint8_t oldest = kWritten - kFrames + 1;
  ASSERT_EQ(s.r.grab_at(oldest * 100u + 50, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.r.last_sequence(), oldest);
  EXPECT_EQ(s.f.bgr[0], oldest);
  EXPECT_EQ(s.f.bgr[4 * 4 * 3 - 1], oldest);
  EXPECT_EQ(s.f.timestamp_us, oldest * 10u - 5);
  ASSERT_EQ(s.r.grab_at((kWritten - 1) * 100u, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.bgr[0], kWritten - 1);
  ASSERT_EQ(s.r.grab_at(kNewest, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.bgr[0], kWritten);
  EXPECT_EQ(s.r.overrun_reads(), 0u);
}

TEST(CameraLinkLockstep, AWriterMoreThanTheRingAheadIsCountedNotGuessed) {
  Slot s("overrun");
  for (uint8_t v = 1; v <= kFrames + 2; ++v) ASSERT_EQ(s.put(v, v * 100u), LinkError::kNone);
  // Frames 1 and 2 (eligible at 250) were overwritten: no older frame is made up.
  EXPECT_EQ(s.r.grab_at(250, s.f), hal::ReadStatus::kNoData);
  EXPECT_EQ(s.r.overrun_reads(), 1u);
  // Before the first frames the ring was not full: nothing eligible is not an overrun.
  Slot t("overrun2");
  ASSERT_EQ(t.put(1, 100), LinkError::kNone);
  EXPECT_EQ(t.r.grab_at(50, t.f), hal::ReadStatus::kNoData);
  EXPECT_EQ(t.r.overrun_reads(), 0u);
}

TEST(CameraLinkLockstep, TimeGoingBackwardsNeverReturnsAnOlderFrame) {
  Slot s("back");
  ASSERT_EQ(s.put(1, 100), LinkError::kNone);
  ASSERT_EQ(s.put(2, 200), LinkError::kNone);
  ASSERT_EQ(s.r.grab_at(200, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.r.grab_at(150, s.f), hal::ReadStatus::kNoData);
  EXPECT_EQ(s.r.last_sequence(), 2u);
}

TEST(CameraLinkLockstep, WriterRefusesPublicationBeforeCaptureOrBeforeThePreviousFrame) {
  Slot s("badtime");
  const std::vector<uint8_t> bgr = flat(4, 7);
  EXPECT_EQ(s.w.write(100, 99, 4, 4, bgr), LinkError::kBadTime);    // published before captured
  ASSERT_EQ(s.w.write(100, 200, 4, 4, bgr), LinkError::kNone);
  EXPECT_EQ(s.w.write(150, 199, 4, 4, bgr), LinkError::kBadTime);   // before the previous one
  EXPECT_EQ(s.w.frames_written(), 1u);
  ASSERT_EQ(s.r.grab_at(kNewest, s.f), hal::ReadStatus::kNew);
  EXPECT_EQ(s.f.timestamp_us, 100u);
  EXPECT_STRNE(link_error_name(LinkError::kBadTime), link_error_name(LinkError::kNone));
}

// Writes a fake slot object: the first words of a header, then zeros up to `bytes`.
void fake_slot(const std::string& name, std::size_t bytes, uint32_t magic, uint32_t version, uint32_t frames) {
  char path[kMaxNameChars + 16];
  ASSERT_TRUE(slot_path(name.c_str(), path));
  ::shm_unlink(path);
  const int fd = ::shm_open(path, O_CREAT | O_RDWR, 0644);
  ASSERT_GE(fd, 0);
  ASSERT_EQ(::ftruncate(fd, static_cast<off_t>(bytes)), 0);
  const uint32_t words[5] = {magic, version, 48, static_cast<uint32_t>(kHeaderBytes), frames};
  const std::size_t n = std::min(sizeof words, bytes);
  ASSERT_EQ(::pwrite(fd, words, n, 0), static_cast<ssize_t>(n));
  ::close(fd);
}

void unlink_slot(const std::string& name) {
  char path[kMaxNameChars + 16];
  if (slot_path(name.c_str(), path)) ::shm_unlink(path);
}

TEST(CameraLinkLayout, ASlotOfAnotherLayoutIsRefusedWithItsVersionNamed) {
  const std::string name = unique_name("layout");
  const std::size_t good = kHeaderBytes + kFrames * 48;
  FrameReader r;
  fake_slot(name, good, kMagic, 1, kFrames);   // the single-frame layout of version 1
  EXPECT_EQ(r.open(name.c_str()), LinkError::kBadVersion);
  EXPECT_EQ(r.found_version(), 1u);
  EXPECT_FALSE(r.is_open());
  EXPECT_NE(std::string(link_error_name(LinkError::kBadVersion)).find("version"), std::string::npos);
  fake_slot(name, good, kMagic + 1, kVersion, kFrames);   // not a camera slot
  EXPECT_EQ(r.open(name.c_str()), LinkError::kBadHeader);
  fake_slot(name, good, kMagic, kVersion, kFrames + 1);   // another frame count
  EXPECT_EQ(r.open(name.c_str()), LinkError::kBadHeader);
  fake_slot(name, good - 1, kMagic, kVersion, kFrames);   // size not header + frames * capacity
  EXPECT_EQ(r.open(name.c_str()), LinkError::kBadHeader);
  fake_slot(name, 4, kMagic, kVersion, kFrames);          // shorter than magic + version
  EXPECT_EQ(r.open(name.c_str()), LinkError::kBadHeader);
  fake_slot(name, good, kMagic, kVersion, kFrames);       // the same words, the right layout
  EXPECT_EQ(r.open(name.c_str()), LinkError::kNone);
  hal::CameraFrame f;
  EXPECT_EQ(r.grab(f), hal::ReadStatus::kNoData);   // nothing written
  unlink_slot(name);
}

// The lockstep under a concurrent writer: the writer runs up to two frames ahead of the
// reader's time (as the simulator may while the firmware still works on a step) and rewrites
// the ring under the reader. The frame returned at each time is exactly the newest one
// published by then, every time: seqlock retries never change which frame a step gets.
TEST(CameraLinkLockstep, ConcurrentWriterAheadNeverChangesTheFrameReturned) {
  const std::string name = unique_name("ahead");
  constexpr uint32_t kSide = 16;
  constexpr uint64_t kPeriodUs = 10;
  constexpr uint64_t kLastFrame = 3000;
  FrameWriter w;
  ASSERT_EQ(w.open(name.c_str(), kSide, kSide), LinkError::kNone);
  FrameReader r;
  ASSERT_EQ(r.open(name.c_str()), LinkError::kNone);
  std::atomic<uint64_t> reader_now{0};
  std::atomic<uint64_t> published{0};   // frames the writer completed
  std::thread writer([&] {
    std::vector<uint8_t> bgr(kSide * kSide * 3);
    for (uint64_t k = 1; k <= kLastFrame; ++k) {
      // Frame k is published at k * period; the writer may be two frames past the reader.
      while (k * kPeriodUs > reader_now.load(std::memory_order_acquire) + 2 * kPeriodUs) std::this_thread::yield();
      std::fill(bgr.begin(), bgr.end(), static_cast<uint8_t>(k & 0xFF));
      ASSERT_EQ(w.write(k * kPeriodUs - 1, k * kPeriodUs, kSide, kSide, bgr), LinkError::kNone);
      published.store(k, std::memory_order_release);
    }
  });
  int wrong = 0, missing = 0, repeats = 0;
  hal::CameraFrame f;
  for (uint64_t now = kPeriodUs / 2; now <= kLastFrame * kPeriodUs; now += kPeriodUs / 2) {
    const uint64_t want = now / kPeriodUs;   // newest frame published by now
    // The lockstep precondition: every frame published by `now` is written before the step.
    while (published.load(std::memory_order_acquire) < want) std::this_thread::yield();
    reader_now.store(now, std::memory_order_release);   // lets the writer run ahead meanwhile
    for (int again = 0; again < 3; ++again) {   // a step may look more than once
      const hal::ReadStatus st = r.grab_at(now, f);
      if (st == hal::ReadStatus::kNew) {
        if (r.last_sequence() != want || f.timestamp_us != want * kPeriodUs - 1) ++wrong;
        for (uint32_t b = 0; b < kSide * kSide * 3; ++b)
          if (f.bgr[b] != static_cast<uint8_t>(want & 0xFF)) {
            ++wrong;
            break;
          }
      } else if (want > 0 && r.last_sequence() != want) {
        ++missing;   // the frame was there and not returned
      } else {
        ++repeats;
      }
    }
  }
  reader_now.store(UINT64_MAX / 2);
  writer.join();
  EXPECT_EQ(wrong, 0);
  EXPECT_EQ(missing, 0) << r.torn_reads() << " torn reads retried";
  EXPECT_GT(repeats, 0);
  EXPECT_EQ(r.last_sequence(), kLastFrame);
  EXPECT_EQ(r.overrun_reads(), 0u);
  w.unlink();
}

}  // namespace
}  // namespace canopy::sitl::camera_link
