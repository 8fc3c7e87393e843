#include "drivers/v4l2/v4l2.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace canopy::v4l2 {

// ---- the kernel ------------------------------------------------------------------------------
namespace {
constexpr int kIoctlRetries = 8;  // EINTR retries before giving up
}

int LinuxDevice::open(const char* path) {
  const int fd = ::open(path, O_RDWR | O_NONBLOCK | O_CLOEXEC);
  return fd >= 0 ? fd : -errno;
}
int LinuxDevice::close(int fd) { return ::close(fd) == 0 ? 0 : -errno; }
int LinuxDevice::ioctl(int fd, unsigned long request, void* arg) {
  for (int i = 0; i < kIoctlRetries; ++i) {
    if (::ioctl(fd, request, arg) == 0) return 0;
    if (errno != EINTR) return -errno;
  }
  return -EINTR;
}
void* LinuxDevice::mmap(int fd, std::size_t length, int64_t offset) {
  void* p = ::mmap(nullptr, length, PROT_READ, MAP_SHARED, fd, static_cast<off_t>(offset));
  return p == MAP_FAILED ? nullptr : p;
}
int LinuxDevice::munmap(void* addr, std::size_t length) {
  return ::munmap(addr, length) == 0 ? 0 : -errno;
}
int LinuxDevice::poll(int fd, int timeout_ms) {
  pollfd p{fd, POLLIN, 0};
  const int r = ::poll(&p, 1, timeout_ms);
  if (r < 0) return -errno;
  if (r == 0) return 0;
  if ((p.revents & (POLLERR | POLLHUP | POLLNVAL)) != 0) return -EIO;
  return 1;
}

// ---- names -----------------------------------------------------------------------------------
const char* to_string(Error e) {
  switch (e) {
    case Error::kBadConfig: return "bad camera config (output size 0 or above 224x224, no device path, or negative poll timeout)";
    case Error::kNoDevice: return "no camera device (open failed)";
    case Error::kNotCaptureDevice: return "not a video capture device (VIDIOC_QUERYCAP)";
    case Error::kNoStreaming: return "capture device without streaming (mmap) I/O";
    case Error::kFormatNotSupported: return "format not supported: the driver does not capture YUYV at a usable size";
    case Error::kBufferSetupFailed: return "capture buffers could not be set up (REQBUFS/QUERYBUF/mmap/QBUF)";
    case Error::kStreamOnFailed: return "VIDIOC_STREAMON failed";
  }
  return "unknown camera error";
}

const char* to_string(GrabFault f) {
  switch (f) {
    case GrabFault::kNone: return "none";
    case GrabFault::kNotStarted: return "camera not started";
    case GrabFault::kTimeout: return "no frame within the poll timeout";
    case GrabFault::kStalled: return "camera stalled (too many consecutive timeouts)";
    case GrabFault::kPollFailed: return "poll failed (device gone?)";
    case GrabFault::kDequeueFailed: return "VIDIOC_DQBUF failed";
    case GrabFault::kBadFrame: return "corrupt or short frame";
    case GrabFault::kRequeueFailed: return "VIDIOC_QBUF (requeue) failed";
  }
  return "unknown";
}

// ---- pixels ----------------------------------------------------------------------------------
namespace {
// BT.601 limited range, 8.8 fixed point (the integer form of ITU-R BT.601's matrix).
constexpr int kLumaOffset = 16, kChromaOffset = 128;
constexpr int kYGain = 298, kVToR = 409, kUToG = 100, kVToG = 208, kUToB = 516;
constexpr int kRound = 128, kShift = 8;
constexpr int kMax8 = 255;

uint8_t clamp8(int v) { return static_cast<uint8_t>(v < 0 ? 0 : (v > kMax8 ? kMax8 : v)); }
}  // namespace

void yuv_to_bgr(uint8_t y, uint8_t u, uint8_t v, uint8_t* bgr) {
  const int c = kYGain * (int{y} - kLumaOffset);
  const int d = int{u} - kChromaOffset;
  const int e = int{v} - kChromaOffset;
  bgr[0] = clamp8((c + kUToB * d + kRound) >> kShift);
  bgr[1] = clamp8((c - kUToG * d - kVToG * e + kRound) >> kShift);
  bgr[2] = clamp8((c + kVToR * e + kRound) >> kShift);
}

void yuyv_to_bgr_resized(std::span<const uint8_t> yuyv, uint32_t width, uint32_t height,
                         uint32_t stride, std::span<uint8_t> bgr, uint32_t out_w, uint32_t out_h) {
  CANOPY_ASSERT(width >= 1 && height >= 1 && out_w >= 1 && out_h >= 1);
  CANOPY_ASSERT(stride >= width * kYuyvBytesPerPixel);
  CANOPY_ASSERT(yuyv.size() >= std::size_t{stride} * height);
  CANOPY_ASSERT(bgr.size() >= std::size_t{out_w} * out_h * kBgrChannels);
  // Centre crop to the output aspect ratio (64-bit products: no overflow for any sizes).
  uint64_t crop_w = width, crop_h = height;
  if (uint64_t{width} * out_h > uint64_t{height} * out_w) {
    crop_w = uint64_t{height} * out_w / out_h;
  } else {
    crop_h = uint64_t{width} * out_h / out_w;
  }
  if (crop_w == 0) crop_w = 1;
  if (crop_h == 0) crop_h = 1;
  const uint64_t x0 = (width - crop_w) / 2, y0 = (height - crop_h) / 2;
  for (uint32_t oy = 0; oy < out_h; ++oy) {
    // Nearest source pixel to the output pixel's centre.
    const uint64_t sy = y0 + (2 * uint64_t{oy} + 1) * crop_h / (2 * uint64_t{out_h});
    const uint8_t* row = yuyv.data() + sy * stride;
    for (uint32_t ox = 0; ox < out_w; ++ox) {
      const uint64_t sx = x0 + (2 * uint64_t{ox} + 1) * crop_w / (2 * uint64_t{out_w});
      const uint8_t* mp = row + (sx / 2) * 4;  // Y0 U Y1 V macropixel
      const uint8_t y = (sx % 2 == 0) ? mp[0] : mp[2];
      uint8_t* px = bgr.data() + (std::size_t{oy} * out_w + ox) * kBgrChannels;
      yuv_to_bgr(y, mp[1], mp[3], px);
    }
  }
}

// ---- camera ----------------------------------------------------------------------------------
Status<Error> Camera::fail(Error e, int neg_errno) {
  last_errno_ = neg_errno < 0 ? -neg_errno : neg_errno;
  close();
  return unexpected(e);
}

Status<Error> Camera::init(const Config& config) {
  close();
  last_errno_ = 0;
  if (config.path == nullptr || config.output_width == 0 || config.output_height == 0 ||
      config.output_width > kMaxOutputWidth || config.output_height > kMaxOutputHeight ||
      config.capture_width == 0 || config.capture_height == 0 || config.poll_timeout_ms < 0) {
    return unexpected(Error::kBadConfig);
  }
  cfg_ = config;
  const int fd = dev_.open(config.path);
  if (fd < 0) return fail(Error::kNoDevice, fd);
  fd_ = fd;

  v4l2_capability cap{};
  if (int r = dev_.ioctl(fd_, VIDIOC_QUERYCAP, &cap); r < 0) return fail(Error::kNotCaptureDevice, r);
  const uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) != 0 ? cap.device_caps : cap.capabilities;
  if ((caps & V4L2_CAP_VIDEO_CAPTURE) == 0) return fail(Error::kNotCaptureDevice, 0);
  if ((caps & V4L2_CAP_STREAMING) == 0) return fail(Error::kNoStreaming, 0);

  v4l2_format f{};
  f.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  f.fmt.pix.width = config.capture_width;
  f.fmt.pix.height = config.capture_height;
  f.fmt.pix.pixelformat = V4L2_PIX_FMT_YUYV;
  f.fmt.pix.field = V4L2_FIELD_NONE;
  if (int r = dev_.ioctl(fd_, VIDIOC_S_FMT, &f); r < 0) return fail(Error::kFormatNotSupported, r);
  // The driver answers with what it will deliver: it must still be YUYV at a sane size.
  const v4l2_pix_format& p = f.fmt.pix;
  if (p.pixelformat != V4L2_PIX_FMT_YUYV || p.width == 0 || p.height == 0 ||
      p.width > kMaxCaptureDimension || p.height > kMaxCaptureDimension) {
    return fail(Error::kFormatNotSupported, 0);
  }
  fmt_.width = p.width;
  fmt_.height = p.height;
  fmt_.bytes_per_line = p.bytesperline != 0 ? p.bytesperline : p.width * static_cast<uint32_t>(kYuyvBytesPerPixel);
  if (fmt_.bytes_per_line < p.width * kYuyvBytesPerPixel) return fail(Error::kFormatNotSupported, 0);
  fmt_.size_image = fmt_.bytes_per_line * p.height;

  v4l2_requestbuffers req{};
  req.count = kRequestedBuffers;
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (int r = dev_.ioctl(fd_, VIDIOC_REQBUFS, &req); r < 0) return fail(Error::kBufferSetupFailed, r);
  if (req.count < kMinBuffers) return fail(Error::kBufferSetupFailed, 0);
  fmt_.buffers = req.count < kRequestedBuffers ? req.count : kRequestedBuffers;
  for (uint32_t i = 0; i < fmt_.buffers; ++i) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = i;
    if (int r = dev_.ioctl(fd_, VIDIOC_QUERYBUF, &b); r < 0) return fail(Error::kBufferSetupFailed, r);
    if (b.length < fmt_.size_image) return fail(Error::kBufferSetupFailed, 0);
    void* addr = dev_.mmap(fd_, b.length, b.m.offset);
    if (addr == nullptr) return fail(Error::kBufferSetupFailed, 0);
    maps_[i] = {addr, b.length};
    if (int r = dev_.ioctl(fd_, VIDIOC_QBUF, &b); r < 0) return fail(Error::kBufferSetupFailed, r);
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (int r = dev_.ioctl(fd_, VIDIOC_STREAMON, &type); r < 0) return fail(Error::kStreamOnFailed, r);
  streaming_ = true;
  consecutive_timeouts_ = 0;
  last_fault_ = GrabFault::kNone;
  return {};
}

void Camera::close() {
  if (fd_ >= 0 && streaming_) {
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    (void)dev_.ioctl(fd_, VIDIOC_STREAMOFF, &type);
  }
  streaming_ = false;
  for (Mapping& m : maps_) {
    if (m.addr != nullptr) (void)dev_.munmap(m.addr, m.length);
    m = {};
  }
  if (fd_ >= 0) (void)dev_.close(fd_);
  fd_ = -1;
  fmt_ = {};
  last_fault_ = GrabFault::kNotStarted;
}

hal::ReadStatus Camera::fault(GrabFault f, SaturatingCounter& c, hal::ReadStatus s) {
  last_fault_ = f;
  c.bump();
  return s;
}

hal::ReadStatus Camera::grab(hal::CameraFrame& out) {
  if (!streaming_) {
    last_fault_ = GrabFault::kNotStarted;
    return hal::ReadStatus::kFault;
  }
  const int ready = dev_.poll(fd_, cfg_.poll_timeout_ms);
  if (ready < 0 && ready != -EINTR) return fault(GrabFault::kPollFailed, counters_.poll_failed, hal::ReadStatus::kFault);
  v4l2_buffer b{};
  b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  b.memory = V4L2_MEMORY_MMAP;
  const int dq = ready > 0 ? dev_.ioctl(fd_, VIDIOC_DQBUF, &b) : -EAGAIN;
  if (dq == -EAGAIN) {
    ++consecutive_timeouts_;
    if (cfg_.max_consecutive_timeouts != 0 && consecutive_timeouts_ >= cfg_.max_consecutive_timeouts) {
      return fault(GrabFault::kStalled, counters_.stalled, hal::ReadStatus::kFault);
    }
    return fault(GrabFault::kTimeout, counters_.timeouts, hal::ReadStatus::kNoData);
  }
  if (dq < 0) return fault(GrabFault::kDequeueFailed, counters_.dequeue_failed, hal::ReadStatus::kFault);
  consecutive_timeouts_ = 0;
  if (b.index >= fmt_.buffers) return fault(GrabFault::kBadFrame, counters_.bad_frames, hal::ReadStatus::kFault);
  const bool bad = (b.flags & V4L2_BUF_FLAG_ERROR) != 0 || b.bytesused < fmt_.size_image;
  if (!bad) {
    const Mapping& m = maps_[b.index];
    yuyv_to_bgr_resized({static_cast<const uint8_t*>(m.addr), m.length}, fmt_.width, fmt_.height,
                        fmt_.bytes_per_line, bgr_, cfg_.output_width, cfg_.output_height);
  }
  const uint64_t stamp_us = static_cast<uint64_t>(b.timestamp.tv_sec) * 1000000u +
                            static_cast<uint64_t>(b.timestamp.tv_usec);
  const bool requeued = dev_.ioctl(fd_, VIDIOC_QBUF, &b) == 0;
  if (bad) return fault(GrabFault::kBadFrame, counters_.bad_frames, hal::ReadStatus::kFault);
  out.timestamp_us = stamp_us;
  out.width = cfg_.output_width;
  out.height = cfg_.output_height;
  out.bgr = bgr_.data();
  counters_.frames.bump();
  if (!requeued) {
    // The frame is good; the buffer is lost to the queue (one fewer in flight).
    last_fault_ = GrabFault::kRequeueFailed;
    counters_.requeue_failed.bump();
  } else {
    last_fault_ = GrabFault::kNone;
  }
  return hal::ReadStatus::kNew;
}

}  // namespace canopy::v4l2
