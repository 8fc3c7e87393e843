// V4L2 camera driven through a fake device: scripted VIDIOC_* answers and frames.
#include "drivers/v4l2/v4l2.hpp"

#include <gtest/gtest.h>
#include <linux/videodev2.h>

#include <cerrno>
#include <cstring>
#include <deque>
#include <memory>
#include <string>
#include <vector>

namespace canopy::v4l2 {
namespace {

constexpr int kFakeFd = 7;
constexpr uint32_t kBufferStride = 1u << 24;  // fake mmap offsets: index * stride

// A capture device whose answers the test scripts. Frames are YUYV images queued by the test;
// each DQBUF copies the next one into a queued buffer.
struct FakeDevice : Device {
  std::string node = "/dev/video0";
  int open_error = 0;                 // -errno returned by open() when set
  uint32_t caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
  int querycap_error = 0;
  uint32_t answer_format = V4L2_PIX_FMT_YUYV;  // what S_FMT answers
  uint32_t answer_width = 0, answer_height = 0;  // 0: grant what was asked
  uint32_t padding = 0;                           // extra bytes per line
  int sfmt_error = 0;
  uint32_t granted_buffers = 4;
  int poll_result = -1;          // scripted poll() answer; -1: ready iff a frame is pending
  int dqbuf_error = 0;
  bool flag_error = false;
  // Recorded
  v4l2_pix_format asked{};
  bool streaming = false;
  int open_fds = 0;
  int mapped = 0;
  std::vector<int> poll_timeouts;
  std::vector<std::vector<uint8_t>> buffers;
  std::vector<bool> queued;
  std::deque<std::vector<uint8_t>> frames;
  uint32_t width = 0, height = 0, stride = 0;
  uint64_t next_stamp_us = 1000000;

  int open(const char* path) override {
    if (open_error != 0) return open_error;
    if (node != path) return -ENOENT;
    ++open_fds;
    return kFakeFd;
  }
  int close(int fd) override {
    EXPECT_EQ(fd, kFakeFd);
    --open_fds;
    return 0;
  }
  void* mmap(int fd, std::size_t length, int64_t offset) override {
    EXPECT_EQ(fd, kFakeFd);
    const auto i = static_cast<std::size_t>(offset / kBufferStride);
    if (i >= buffers.size() || length > buffers[i].size()) return nullptr;
    ++mapped;
    return buffers[i].data();
  }
  int munmap(void*, std::size_t) override {
    --mapped;
    return 0;
  }
  int poll(int, int timeout_ms) override {
    poll_timeouts.push_back(timeout_ms);
    if (poll_result >= 0 || poll_result < -1) return poll_result;
    return frames.empty() ? 0 : 1;
  }
  int ioctl(int fd, unsigned long request, void* arg) override {
    EXPECT_EQ(fd, kFakeFd);
    if (request == VIDIOC_QUERYCAP) {
      if (querycap_error != 0) return querycap_error;
      auto* c = static_cast<v4l2_capability*>(arg);
      c->capabilities = caps | V4L2_CAP_DEVICE_CAPS;
      c->device_caps = caps;
      return 0;
    }
    if (request == VIDIOC_S_FMT) {
      if (sfmt_error != 0) return sfmt_error;
      auto* f = static_cast<v4l2_format*>(arg);
      asked = f->fmt.pix;
      width = answer_width != 0 ? answer_width : f->fmt.pix.width;
      height = answer_height != 0 ? answer_height : f->fmt.pix.height;
      stride = width * 2 + padding;
      f->fmt.pix.width = width;
      f->fmt.pix.height = height;
      f->fmt.pix.pixelformat = answer_format;
      f->fmt.pix.bytesperline = stride;
      f->fmt.pix.sizeimage = stride * height;
      return 0;
    }
    if (request == VIDIOC_REQBUFS) {
      auto* r = static_cast<v4l2_requestbuffers*>(arg);
      EXPECT_EQ(r->memory, V4L2_MEMORY_MMAP);
      r->count = std::min(r->count, granted_buffers);
      buffers.assign(r->count, std::vector<uint8_t>(std::size_t{stride} * height));
      queued.assign(r->count, false);
      return 0;
    }
    if (request == VIDIOC_QUERYBUF) {
      auto* b = static_cast<v4l2_buffer*>(arg);
      if (b->index >= buffers.size()) return -EINVAL;
      b->length = static_cast<uint32_t>(buffers[b->index].size());
      b->m.offset = b->index * kBufferStride;
      return 0;
    }
    if (request == VIDIOC_QBUF) {
      auto* b = static_cast<v4l2_buffer*>(arg);
      if (b->index >= buffers.size() || queued[b->index]) return -EINVAL;
      queued[b->index] = true;
      return 0;
    }
    if (request == VIDIOC_DQBUF) {
      if (dqbuf_error != 0) return dqbuf_error;
      if (frames.empty()) return -EAGAIN;
      for (uint32_t i = 0; i < buffers.size(); ++i) {
        if (!queued[i]) continue;
        queued[i] = false;
        auto* b = static_cast<v4l2_buffer*>(arg);
        const std::vector<uint8_t>& f = frames.front();
        std::memcpy(buffers[i].data(), f.data(), std::min(f.size(), buffers[i].size()));
        b->index = i;
        b->bytesused = static_cast<uint32_t>(std::min(f.size(), buffers[i].size()));
        b->flags = flag_error ? V4L2_BUF_FLAG_ERROR : 0u;
        b->timestamp.tv_sec = static_cast<time_t>(next_stamp_us / 1000000);
        b->timestamp.tv_usec = static_cast<suseconds_t>(next_stamp_us % 1000000);
        next_stamp_us += 33333;
        frames.pop_front();
        return 0;
      }
      return -EAGAIN;  // every buffer is with the application
    }
    if (request == VIDIOC_STREAMON) { streaming = true; return 0; }
    if (request == VIDIOC_STREAMOFF) { streaming = false; return 0; }
    ADD_FAILURE() << "unexpected ioctl " << request;
    return -ENOTTY;
  }

  // A frame of the negotiated size filled from f(x, y) -> {y, u, v} per pixel pair.
  template <typename F>
  void push_frame(F yuv_at) {
    std::vector<uint8_t> img(std::size_t{stride} * height, 0);
    for (uint32_t y = 0; y < height; ++y) {
      for (uint32_t x = 0; x < width; x += 2) {
        uint8_t* mp = img.data() + std::size_t{y} * stride + x * 2;
        const auto a = yuv_at(x, y), b = yuv_at(x + 1, y);
        mp[0] = a[0];
        mp[1] = a[1];
        mp[2] = b[0];
        mp[3] = a[2];
      }
    }
    frames.push_back(std::move(img));
  }
};

Config small_config() {
  Config c;
  c.capture_width = 128;
  c.capture_height = 96;
  c.output_width = 64;
  c.output_height = 64;
  c.max_consecutive_timeouts = 3;
  return c;
}

struct Rig {
  FakeDevice dev;
  std::unique_ptr<Camera> cam = std::make_unique<Camera>(dev);  // ~150 KB: not on the stack
};

// Reference BT.601 (limited range) in floating point, as the standard writes it.
std::array<double, 3> bt601_bgr(double y, double u, double v) {
  const double r = 1.164 * (y - 16) + 1.596 * (v - 128);
  const double g = 1.164 * (y - 16) - 0.392 * (u - 128) - 0.813 * (v - 128);
  const double b = 1.164 * (y - 16) + 2.017 * (u - 128);
  auto c = [](double x) { return x < 0 ? 0.0 : (x > 255 ? 255.0 : x); };
  return {c(b), c(g), c(r)};
}

TEST(V4l2Camera, NegotiatesYuyvAtTheAskedSizeAndStartsStreaming) {
  Rig r;
  ASSERT_TRUE(r.cam->init(small_config()));
  EXPECT_EQ(r.dev.asked.pixelformat, V4L2_PIX_FMT_YUYV);
  EXPECT_EQ(r.dev.asked.width, 128u);
  EXPECT_EQ(r.dev.asked.height, 96u);
  EXPECT_EQ(r.cam->negotiated().width, 128u);
  EXPECT_EQ(r.cam->negotiated().buffers, 4u);
  EXPECT_EQ(r.dev.mapped, 4);
  EXPECT_TRUE(r.dev.streaming);
  for (bool q : r.dev.queued) EXPECT_TRUE(q);
}

TEST(V4l2Camera, AcceptsTheDriversAdjustedSizeAndLinePadding) {
  Rig r;
  r.dev.answer_width = 160;
  r.dev.answer_height = 120;
  r.dev.padding = 64;
  ASSERT_TRUE(r.cam->init(small_config()));
  EXPECT_EQ(r.cam->negotiated().width, 160u);
  EXPECT_EQ(r.cam->negotiated().height, 120u);
  EXPECT_EQ(r.cam->negotiated().bytes_per_line, 160u * 2 + 64);
  r.dev.push_frame([](uint32_t, uint32_t) { return std::array<uint8_t, 3>{235, 128, 128}; });
  hal::CameraFrame f;
  ASSERT_EQ(r.cam->grab(f), hal::ReadStatus::kNew);
  for (std::size_t i = 0; i < 64u * 64 * 3; ++i) ASSERT_EQ(f.bgr[i], 255) << i;
}

TEST(V4l2Camera, DriverAnsweringAnotherFormatIsFormatNotSupported) {
  Rig r;
  r.dev.answer_format = V4L2_PIX_FMT_MJPEG;
  auto s = r.cam->init(small_config());
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kFormatNotSupported);
  EXPECT_NE(std::string(to_string(s.error())).find("format not supported"), std::string::npos);
  EXPECT_EQ(r.dev.open_fds, 0);  // released
}

TEST(V4l2Camera, DriverRefusingSetFormatIsFormatNotSupported) {
  Rig r;
  r.dev.sfmt_error = -EINVAL;
  auto s = r.cam->init(small_config());
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kFormatNotSupported);
  EXPECT_EQ(r.cam->last_errno(), EINVAL);
}

TEST(V4l2Camera, MissingDeviceIsNoDeviceWithErrno) {
  Rig r;
  Config c = small_config();
  c.path = "/dev/video9";
  auto s = r.cam->init(c);
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kNoDevice);
  EXPECT_EQ(r.cam->last_errno(), ENOENT);
  EXPECT_NE(std::string(to_string(s.error())).find("no camera device"), std::string::npos);
  hal::CameraFrame f;
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kFault);
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kNotStarted);
}

TEST(V4l2Camera, RealKernelMissingNodeIsNoDevice) {
  LinuxDevice dev;
  auto cam = std::make_unique<Camera>(dev);
  Config c = small_config();
  c.path = "/nonexistent/canopy-video-node";
  auto s = cam->init(c);
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kNoDevice);
  EXPECT_EQ(cam->last_errno(), ENOENT);
}

TEST(V4l2Camera, RealKernelNonV4l2FileIsNotACaptureDevice) {
  LinuxDevice dev;
  auto cam = std::make_unique<Camera>(dev);
  Config c = small_config();
  c.path = "/dev/null";  // opens, but VIDIOC_QUERYCAP is not a /dev/null ioctl
  auto s = cam->init(c);
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kNotCaptureDevice);
}

TEST(V4l2Camera, DeviceWithoutCaptureOrStreamingIsRefusedByName) {
  Rig r;
  r.dev.caps = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_STREAMING;
  auto s = r.cam->init(small_config());
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kNotCaptureDevice);
  Rig r2;
  r2.dev.caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_READWRITE;
  auto s2 = r2.cam->init(small_config());
  ASSERT_FALSE(s2);
  EXPECT_EQ(s2.error(), Error::kNoStreaming);
  Rig r3;
  r3.dev.querycap_error = -ENOTTY;
  auto s3 = r3.cam->init(small_config());
  ASSERT_FALSE(s3);
  EXPECT_EQ(s3.error(), Error::kNotCaptureDevice);
  EXPECT_EQ(r3.dev.open_fds, 0);
}

TEST(V4l2Camera, TooFewBuffersIsABufferSetupErrorAndReleasesEverything) {
  Rig r;
  r.dev.granted_buffers = 1;
  auto s = r.cam->init(small_config());
  ASSERT_FALSE(s);
  EXPECT_EQ(s.error(), Error::kBufferSetupFailed);
  EXPECT_EQ(r.dev.open_fds, 0);
  EXPECT_EQ(r.dev.mapped, 0);
}

TEST(V4l2Camera, BadConfigIsRefusedBeforeTouchingTheDevice) {
  Rig r;
  Config c = small_config();
  c.output_width = 0;
  EXPECT_EQ(r.cam->init(c).error(), Error::kBadConfig);
  c = small_config();
  c.output_width = kMaxOutputWidth + 1;
  EXPECT_EQ(r.cam->init(c).error(), Error::kBadConfig);
  c = small_config();
  c.poll_timeout_ms = -1;
  EXPECT_EQ(r.cam->init(c).error(), Error::kBadConfig);
  EXPECT_EQ(r.dev.open_fds, 0);
}

TEST(V4l2Camera, ConvertsKnownYuyvPixelsToBt601Bgr) {
  // Standard BT.601 limited-range points: black, white, red, green, blue, mid grey.
  const std::array<std::array<uint8_t, 3>, 6> yuv = {{
      {16, 128, 128}, {235, 128, 128}, {81, 90, 240}, {145, 54, 34}, {41, 240, 110}, {126, 128, 128}}};
  const std::array<std::array<uint8_t, 3>, 6> expected_bgr = {{
      {0, 0, 0}, {255, 255, 255}, {0, 0, 255}, {0, 255, 0}, {255, 0, 0}, {128, 128, 128}}};
  for (std::size_t i = 0; i < yuv.size(); ++i) {
    uint8_t bgr[3];
    yuv_to_bgr(yuv[i][0], yuv[i][1], yuv[i][2], bgr);
    const auto ref = bt601_bgr(yuv[i][0], yuv[i][1], yuv[i][2]);
    for (int ch = 0; ch < 3; ++ch) {
      EXPECT_NEAR(bgr[ch], expected_bgr[i][static_cast<std::size_t>(ch)], 2) << "point " << i << " ch " << ch;
      EXPECT_NEAR(bgr[ch], ref[static_cast<std::size_t>(ch)], 1.0) << "point " << i << " ch " << ch;
    }
  }
}

TEST(V4l2Camera, GrabReturnsBgrFrameResizedTo64x64WithDriverTimestamp) {
  Rig r;
  ASSERT_TRUE(r.cam->init(small_config()));
  // 128x96 frame: left half red, right half blue (horizontal split survives the centre crop).
  r.dev.push_frame([](uint32_t x, uint32_t) {
    return x < 64 ? std::array<uint8_t, 3>{81, 90, 240} : std::array<uint8_t, 3>{41, 240, 110};
  });
  hal::CameraFrame f;
  ASSERT_EQ(r.cam->grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(f.width, 64);
  EXPECT_EQ(f.height, 64);
  EXPECT_EQ(f.timestamp_us, 1000000u);
  ASSERT_NE(f.bgr, nullptr);
  const uint8_t* left = f.bgr + (32 * 64 + 5) * 3;
  const uint8_t* right = f.bgr + (32 * 64 + 60) * 3;
  EXPECT_GE(left[2], 250);
  EXPECT_LE(left[0], 5);
  EXPECT_GE(right[0], 250);
  EXPECT_LE(right[2], 5);
  EXPECT_EQ(r.cam->counters().frames.value, 1u);
  // The buffer went back to the driver.
  for (bool q : r.dev.queued) EXPECT_TRUE(q);
}

TEST(V4l2Camera, ResizeCentreCropsToSquareAndSamplesPixelCentres) {
  // 128x96 source, Y encodes the column (x + 16 so it stays in range), rows a second channel in
  // U. Square output crops columns 16..111; output column ox samples source 16 + (2ox+1)*96/128.
  const uint32_t w = 128, h = 96, stride = w * 2;
  std::vector<uint8_t> img(std::size_t{stride} * h);
  for (uint32_t y = 0; y < h; ++y)
    for (uint32_t x = 0; x < w; ++x) {
      img[y * stride + x * 2] = static_cast<uint8_t>(x + 16);                 // Y
      img[y * stride + x * 2 + 1] = 128;  // U and V neutral (grey)
    }
  std::vector<uint8_t> out(64 * 64 * 3);
  yuyv_to_bgr_resized(img, w, h, stride, out, 64, 64);
  for (uint32_t ox = 0; ox < 64; ++ox) {
    const uint32_t sx = 16 + (2 * ox + 1) * 96 / 128;
    uint8_t expect[3];
    yuv_to_bgr(static_cast<uint8_t>(sx + 16), 128, 128, expect);
    for (uint32_t oy : {0u, 31u, 63u}) {
      EXPECT_EQ(out[(oy * 64 + ox) * 3 + 1], expect[1]) << "ox " << ox << " oy " << oy;
    }
  }
  // First output column is near the crop's left edge, last near its right edge.
  uint8_t first[3], last[3];
  yuv_to_bgr(16 + 16, 128, 128, first);
  yuv_to_bgr(16 + 111, 128, 128, last);
  EXPECT_NEAR(out[1], first[1], 2);
  EXPECT_NEAR(out[63 * 3 + 1], last[1], 2);
}

TEST(V4l2Camera, NoFrameWithinTimeoutIsNoDataThenStalledIsFault) {
  Rig r;
  Config c = small_config();
  c.poll_timeout_ms = 5;
  ASSERT_TRUE(r.cam->init(c));
  hal::CameraFrame f;
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kNoData);
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kTimeout);
  EXPECT_EQ(r.dev.poll_timeouts.back(), 5);
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kNoData);
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kFault);  // third in a row: max_consecutive_timeouts
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kStalled);
  EXPECT_EQ(r.cam->counters().timeouts.value, 2u);
  EXPECT_EQ(r.cam->counters().stalled.value, 1u);
  // A frame ends the stall.
  r.dev.push_frame([](uint32_t, uint32_t) { return std::array<uint8_t, 3>{16, 128, 128}; });
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kNew);
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kNoData);
}

TEST(V4l2Camera, DequeueEagainAfterReadyPollIsNoData) {
  Rig r;
  ASSERT_TRUE(r.cam->init(small_config()));
  r.dev.poll_result = 1;  // says ready, but no frame: DQBUF answers EAGAIN
  hal::CameraFrame f;
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kNoData);
}

TEST(V4l2Camera, DeviceErrorsWhileStreamingAreFaultsByName) {
  Rig r;
  ASSERT_TRUE(r.cam->init(small_config()));
  hal::CameraFrame f;
  r.dev.poll_result = -EIO;  // unplugged
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kFault);
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kPollFailed);
  r.dev.poll_result = 1;
  r.dev.dqbuf_error = -ENODEV;
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kFault);
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kDequeueFailed);
  r.dev.dqbuf_error = 0;
  r.dev.poll_result = -1;
  r.dev.flag_error = true;
  r.dev.push_frame([](uint32_t, uint32_t) { return std::array<uint8_t, 3>{16, 128, 128}; });
  EXPECT_EQ(r.cam->grab(f), hal::ReadStatus::kFault);
  EXPECT_EQ(r.cam->last_fault(), GrabFault::kBadFrame);
  for (bool q : r.dev.queued) EXPECT_TRUE(q);  // the bad buffer was requeued
}

TEST(V4l2Camera, CloseStopsStreamingUnmapsAndClosesOnce) {
  Rig r;
  ASSERT_TRUE(r.cam->init(small_config()));
  r.cam->close();
  EXPECT_FALSE(r.dev.streaming);
  EXPECT_EQ(r.dev.mapped, 0);
  EXPECT_EQ(r.dev.open_fds, 0);
  r.cam->close();
  EXPECT_EQ(r.dev.open_fds, 0);
}

}  // namespace
}  // namespace canopy::v4l2
