// sitl/camera: software camera for SITL: casts one ray per pixel into a sitl/environments world
// and shades it (Lambert + ambient, sky gradient with sun glow, distance fog, procedural bark /
// foliage / grass / litter / snow / rock textures), producing 8-bit BGR frames (HWC, top row
// first). Host-only. The ray table is built once per configuration; render() allocates nothing
// and writes into the caller's buffer; deterministic (no noise that changes between frames).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "sitl/environments/environments.hpp"

namespace canopy::sitl::camera {

struct CameraConfig {
  int width = 64;              // pixels, 1..4096
  int height = 64;             // pixels, 1..4096
  double hfov_deg = 90.0;      // horizontal field of view, (0, 170]
  double pitch_deg = 0.0;      // camera tilt relative to body +X, positive up, [-90, 90]
};

// Empty when the configuration is usable, else a message naming the bad field.
std::optional<std::string> validate(const CameraConfig& config);

class Camera {
 public:
  // Precondition: validate(config) is empty (checked: an invalid config throws
  // std::invalid_argument with validate()'s message).
  explicit Camera(const CameraConfig& config);

  const CameraConfig& config() const { return config_; }
  std::size_t frame_bytes() const {
    return static_cast<std::size_t>(config_.width) * static_cast<std::size_t>(config_.height) * 3u;
  }

  // Renders the view of a camera on a body at position p (NED, m) with attitude q (body to
  // world), looking along body +X (pitched by pitch_deg). `bgr` must hold frame_bytes() bytes
  // (returns false and writes nothing otherwise).
  bool render(const env::Environment& world, const Eigen::Vector3d& p_ned, const Eigen::Quaterniond& q,
              std::span<uint8_t> bgr) const;

 private:
  CameraConfig config_;
  std::vector<Eigen::Vector3f> rays_body_;   // unit directions in the body frame, row-major
};

// Writes a binary PPM (P6, RGB on disk) from a BGR buffer. Returns an error message on failure.
std::optional<std::string> write_ppm(const std::string& path, int width, int height,
                                     std::span<const uint8_t> bgr);

}  // namespace canopy::sitl::camera
