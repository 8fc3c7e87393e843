// convert: topic fields <-> the Eigen types the algorithms use, and the two attitude reductions
// several stages need (yaw, cos tilt). Exact copies (no arithmetic besides yaw/tilt), so a value
// read back from a topic is bit-identical to the one published. Header-only, no state.
#pragma once

#include <cmath>

#include "firmware/math/math.hpp"
#include "firmware/topics/topics.hpp"

namespace canopy::stages {

inline constexpr float kDegToRad = 0.017453292f;
inline constexpr float kRadToDeg = 57.29578f;

inline math::Quat<float> quat_of(const float (&q)[4]) {
  return math::Quat<float>(q[0], q[1], q[2], q[3]);
}
inline void store(const math::Quat<float>& q, float (&out)[4]) {
  out[0] = q.w();
  out[1] = q.x();
  out[2] = q.y();
  out[3] = q.z();
}
inline math::Vec3<float> vec3_of(const float (&v)[3]) { return math::Vec3<float>(v[0], v[1], v[2]); }

// Yaw (ZYX, rad) of a body-to-world quaternion.
inline float yaw_of(const math::Quat<float>& q) {
  return std::atan2(2.0f * (q.w() * q.z() + q.x() * q.y()),
                    1.0f - 2.0f * (q.y() * q.y() + q.z() * q.z()));
}
// cos(tilt): body down against world down.
inline float cos_tilt_of(const math::Quat<float>& q) {
  return q.w() * q.w() - q.x() * q.x() - q.y() * q.y() + q.z() * q.z();
}

// The estimate as the outer loops use it.
struct LocalPosition {
  math::Vec3<float> position_ned_m = math::Vec3<float>::Zero();
  math::Vec3<float> velocity_ned_m_s = math::Vec3<float>::Zero();
  float height_agl_m = 0.0f;
  bool z_valid = false;
  bool xy_valid = false;
};
inline LocalPosition local_position_of(const topics::VehicleLocalPosition& m) {
  LocalPosition p;
  p.position_ned_m = math::Vec3<float>(m.x, m.y, m.z);
  p.velocity_ned_m_s = math::Vec3<float>(m.vx, m.vy, m.vz);
  p.height_agl_m = m.dist_bottom;
  p.z_valid = m.z_valid;
  p.xy_valid = m.xy_valid;
  return p;
}

}  // namespace canopy::stages
