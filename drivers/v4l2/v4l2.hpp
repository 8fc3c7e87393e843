// v4l2: a Video4Linux2 capture camera as hal::Camera (linux-aarch64 board, host tests).
// Owns one capture device: format negotiation (YUYV), mmap buffers allocated at init, and the
// conversion of each frame to BGR at the network's input size (centre crop + resize). Never
// allocates after init() and never blocks longer than Config::poll_timeout_ms in grab().
// Every open/ioctl/mmap/poll goes through v4l2::Device, so tests drive it with a fake device.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>

#include "firmware/base/base.hpp"
#include "firmware/hal/hal.hpp"

namespace canopy::v4l2 {

// The system calls the camera makes. Each returns what the kernel would, with errors as
// -errno (never through errno). LinuxDevice forwards to the kernel.
class Device {
 public:
  virtual ~Device() = default;
  virtual int open(const char* path) = 0;                         // fd >= 0, or -errno
  virtual int close(int fd) = 0;                                  // 0 or -errno
  virtual int ioctl(int fd, unsigned long request, void* arg) = 0;  // 0 or -errno
  // Maps `length` bytes at `offset` (from VIDIOC_QUERYBUF) read-only; nullptr on failure.
  virtual void* mmap(int fd, std::size_t length, int64_t offset) = 0;
  virtual int munmap(void* addr, std::size_t length) = 0;
  // Waits up to timeout_ms (0 = just look) for a readable fd: 1 ready, 0 timed out, -errno
  // (POLLERR/POLLHUP/POLLNVAL read as -EIO).
  virtual int poll(int fd, int timeout_ms) = 0;
};

// The real kernel (open/ioctl/mmap/poll from libc). Stateless.
class LinuxDevice final : public Device {
 public:
  int open(const char* path) override;
  int close(int fd) override;
  int ioctl(int fd, unsigned long request, void* arg) override;
  void* mmap(int fd, std::size_t length, int64_t offset) override;
  int munmap(void* addr, std::size_t length) override;
  int poll(int fd, int timeout_ms) override;
};

enum class Error : uint8_t {
  kBadConfig,           // output size 0 or above the maxima, no path, poll timeout < 0
  kNoDevice,            // open() failed (no such device node, or not permitted: see last_errno)
  kNotCaptureDevice,    // VIDIOC_QUERYCAP failed or the device has no video capture
  kNoStreaming,         // capture device without streaming (mmap) I/O
  kFormatNotSupported,  // the driver refused YUYV or answered another format / a bad size
  kBufferSetupFailed,   // REQBUFS/QUERYBUF/mmap/QBUF failed or fewer than kMinBuffers granted
  kStreamOnFailed,      // VIDIOC_STREAMON failed
};
const char* to_string(Error e);

// Why the last grab() did not return kNew (counted per reason, for the CLI).
enum class GrabFault : uint8_t {
  kNone,
  kNotStarted,    // grab() before a successful init()
  kTimeout,       // nothing ready within the poll timeout (kNoData)
  kStalled,       // max_consecutive_timeouts empty polls in a row (kFault until a frame comes)
  kPollFailed,    // poll() error, e.g. the device was unplugged (kFault)
  kDequeueFailed, // VIDIOC_DQBUF error other than EAGAIN (kFault)
  kBadFrame,      // buffer flagged V4L2_BUF_FLAG_ERROR, short, or bad index (kFault)
  kRequeueFailed, // VIDIOC_QBUF of the used buffer failed (the frame is still returned)
};
const char* to_string(GrabFault f);

inline constexpr uint16_t kMaxOutputWidth = 224;   // largest network preset input (paper)
inline constexpr uint16_t kMaxOutputHeight = 224;
inline constexpr uint32_t kMaxCaptureDimension = 8192;  // px, sanity bound on driver answers
inline constexpr uint32_t kRequestedBuffers = 4;
inline constexpr uint32_t kMinBuffers = 2;          // one being filled, one being read
inline constexpr std::size_t kBgrChannels = 3;
inline constexpr std::size_t kYuyvBytesPerPixel = 2;

struct Config {
  const char* path = "/dev/video0";
  uint16_t capture_width = 640;    // asked of the driver (it may pick a nearby size)
  uint16_t capture_height = 480;
  uint16_t output_width = 64;      // network input size (f405 preset: 64x64)
  uint16_t output_height = 64;
  int poll_timeout_ms = 0;         // 0 = non-blocking grab()
  uint32_t max_consecutive_timeouts = 100;  // then kFault (kStalled); 0 = never
};

// The format the driver agreed to (after VIDIOC_S_FMT).
struct Negotiated {
  uint32_t width = 0;
  uint32_t height = 0;
  uint32_t bytes_per_line = 0;
  uint32_t size_image = 0;
  uint32_t buffers = 0;
};

struct GrabCounters {
  SaturatingCounter frames, timeouts, stalled, poll_failed, dequeue_failed, bad_frames,
      requeue_failed;
};

// BT.601 limited-range YUV (Y 16..235, U/V 16..240) to 8-bit BGR, integer arithmetic.
void yuv_to_bgr(uint8_t y, uint8_t u, uint8_t v, uint8_t* bgr);

// Centre-crops a YUYV image to the output's aspect ratio and resizes it (nearest pixel centre)
// to out_w x out_h BGR. Preconditions: width, height >= 1, stride >= 2*width, yuyv holds
// stride*height bytes, bgr holds out_w*out_h*3 bytes.
void yuyv_to_bgr_resized(std::span<const uint8_t> yuyv, uint32_t width, uint32_t height,
                         uint32_t stride, std::span<uint8_t> bgr, uint32_t out_w, uint32_t out_h);

class Camera final : public hal::Camera {
 public:
  explicit Camera(Device& device) : dev_(device) {}
  ~Camera() override { close(); }
  Camera(const Camera&) = delete;
  Camera& operator=(const Camera&) = delete;

  // Opens, negotiates YUYV, maps and queues the buffers, starts streaming. On failure
  // everything acquired is released and the error names the step (errno in last_errno()).
  Status<Error> init(const Config& config);
  // Stops streaming, unmaps, closes. Safe to call twice.
  void close();

  // kNew: a frame (output size, BGR, driver timestamp in us) valid until the next grab().
  // kNoData: nothing ready within poll_timeout_ms. kFault: not started, stalled, or the device
  // failed (last_fault() says which). Never allocates.
  hal::ReadStatus grab(hal::CameraFrame& out) override;

  bool started() const { return fd_ >= 0; }
  const Negotiated& negotiated() const { return fmt_; }
  int last_errno() const { return last_errno_; }
  GrabFault last_fault() const { return last_fault_; }
  const GrabCounters& counters() const { return counters_; }

 private:
  struct Mapping {
    void* addr = nullptr;
    std::size_t length = 0;
  };
  Status<Error> fail(Error e, int neg_errno);
  hal::ReadStatus fault(GrabFault f, SaturatingCounter& c, hal::ReadStatus s);

  Device& dev_;
  Config cfg_{};
  int fd_ = -1;
  bool streaming_ = false;
  Negotiated fmt_{};
  std::array<Mapping, kRequestedBuffers> maps_{};
  int last_errno_ = 0;
  GrabFault last_fault_ = GrabFault::kNotStarted;
  uint32_t consecutive_timeouts_ = 0;
  GrabCounters counters_{};
  std::array<uint8_t, std::size_t{kMaxOutputWidth} * kMaxOutputHeight * kBgrChannels> bgr_{};
};

}  // namespace canopy::v4l2
