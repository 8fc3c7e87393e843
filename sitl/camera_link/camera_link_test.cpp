// sitl/camera_link: a frame written by one object is read whole by another; seqlock under a
// concurrent writer never yields a torn frame.
#include <gtest/gtest.h>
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
  ASSERT_EQ(w.write(123456, 6, 4, bgr), LinkError::kNone);
  ASSERT_EQ(r.grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.timestamp_us, 123456u);
  EXPECT_EQ(f.width, 6);
  EXPECT_EQ(f.height, 4);
  ASSERT_NE(f.bgr, nullptr);
  EXPECT_EQ(std::vector<uint8_t>(f.bgr, f.bgr + bgr.size()), bgr);
  EXPECT_EQ(r.last_sequence(), 1u);
  EXPECT_EQ(r.grab(f), hal::ReadStatus::kNoData);   // same frame again is not new
  bgr[0] = 99;
  ASSERT_EQ(w.write(223456, 6, 4, bgr), LinkError::kNone);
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
  EXPECT_EQ(w.write(0, 4, 4, small), LinkError::kNotOpen);
  ASSERT_EQ(w.open(name.c_str(), 4, 4), LinkError::kNone);
  std::vector<uint8_t> big(5 * 5 * 3);
  EXPECT_EQ(w.write(0, 5, 5, big), LinkError::kTooLarge);
  EXPECT_EQ(w.write(0, 4, 4, big), LinkError::kTooLarge);   // buffer size does not match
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
      w.write(k, kW, kH, bgr);   // timestamp k, every byte k mod 256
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

}  // namespace
}  // namespace canopy::sitl::camera_link
